"""One typed record per measurement kind the localiser fuses.

A record is made when a sensor message passes its checks, queued, then fused (or gated) in the
re-filter window; it keeps the filter state right after its first fusion, so that a late
measurement can be fused before it and the record replayed (the same values, nothing recounted).
``kind`` names it in the counters (``odom_fused``, ``gated_by_kind`` ...).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, ClassVar, NamedTuple

import numpy as np

from robotnav.localization.ekf import LinearModel


class GyroSample(NamedTuple):
    """One gyro reading as it arrived: its stamp, arrival sequence number, and yaw rate (rad/s)."""

    t: float
    seq: int
    rate_radps: float


@dataclasses.dataclass(eq=False, slots=True)
class Measurement:
    t: float                            # the stamp it is fused at (s)
    seq: int                            # arrival order (breaks ties between equal stamps)
    z: np.ndarray | None
    R: np.ndarray | None
    model: LinearModel
    x: np.ndarray | None = None         # the state after its first fusion (None: not fused yet)
    P: np.ndarray | None = None
    force: bool = False                 # fused past the gate (consecutive gating, relocalisation)
    inflate: np.ndarray | None = None   # pose variance added before fusing (relocalisation)
    counted: list[tuple[str, int]] = dataclasses.field(default_factory=list)
    """Counters its first fusion raised (taken back if it is regrouped)."""

    kind: ClassVar[str] = ""

    @property
    def fused(self) -> bool:
        return self.x is not None

    def order(self) -> tuple[float, int]:
        return self.t, self.seq


@dataclasses.dataclass(eq=False, slots=True)
class WheelMeasurement(Measurement):
    """The body twist from wheel odometry, stamped at its interval's midpoint."""

    rel_std: float | None = None  # R then holds stds, plus rel_std x |the filter's twist| at fusion
    wheel_t: float = 0.0          # the wheel report's own stamp (for the odometry timeout)

    kind: ClassVar[str] = "odom"


@dataclasses.dataclass(eq=False, slots=True)
class GyroMeasurement(Measurement):
    """A group of gyro samples: the mean rate at the mean stamp (a raw one holds one sample)."""

    samples: list[GyroSample] = dataclasses.field(default_factory=list)
    lead: bool = False  # the first sample after another yaw-rate measurement (fused on its own)

    kind: ClassVar[str] = "gyro"


@dataclasses.dataclass(eq=False, slots=True)
class MagMeasurement(Measurement):
    """Yaw from the calibrated magnetometer."""

    kind: ClassVar[str] = "mag"


@dataclasses.dataclass(eq=False, slots=True)
class PoseMeasurement(Measurement):
    """An absolute pose of base_link in the map (an operator's fix)."""

    kind: ClassVar[str] = "pose"


MatchFn = Callable[[], "tuple[np.ndarray, np.ndarray] | None"]


@dataclasses.dataclass(eq=False, slots=True)
class ScanMatchMeasurement(Measurement):
    """A scan matched against the map at its mid-revolution stamp. The match runs once, against
    the prior at fusion time (``match``, then dropped); its pose and covariance are what is
    replayed. A rejected match is never fused."""

    match: MatchFn | None = None

    kind: ClassVar[str] = "scan"


YawRateMeasurement = (WheelMeasurement, GyroMeasurement)
"""The measurements of the yaw rate: they shape the gyro groups."""
