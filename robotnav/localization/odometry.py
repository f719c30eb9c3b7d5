"""Wheel odometry: cumulative encoder counts → the body twist over each interval.

Counts are cumulative and signed. The first sample (and the first after a gap or a rejected
sample) only sets the reference. With ``wrap_counts`` = M > 0 the counter is taken modulo M and a
delta is unwrapped into [-M/2, M/2). The twist is the mean over the interval, so it is stamped at
the interval's midpoint, where a mean velocity best represents the instantaneous one.

Standstill: while no wheel has moved a single count for ``still_s`` seconds, each body rate is
bounded by one count per wheel over that time (``standstill_bound``), far tighter than one
interval's quantisation; the localiser then fuses a zero twist with that bound, which pins the
gyro bias whenever the robot stops.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robotnav.core.types import WheelState


@dataclass(frozen=True)
class OdomTwist:
    stamp: float            # interval midpoint
    twist: np.ndarray       # (vx, vy, wz) body frame, mean over the interval
    interval_s: float
    still_s: float = 0.0    # how long no wheel has moved by a single count (0 if one just did)


@dataclass(frozen=True)
class OdomReject:
    reason: str             # "first", "duplicate", "gap", "out_of_order", "nonfinite", "implausible"


class WheelOdometry:
    def __init__(self, kinematics, counts_per_rev: int, wrap_counts: int = 0,
                 max_interval_s: float = 0.5, max_speed_mps: float = 3.0,
                 max_yaw_rate_radps: float = 20.0) -> None:
        if counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev must be > 0, got {counts_per_rev}")
        self._kin = kinematics
        self._rad_per_count = 2.0 * math.pi / counts_per_rev
        self._wrap = int(wrap_counts)
        self._max_interval = max_interval_s
        self._max_speed = max_speed_mps
        self._max_wz = max_yaw_rate_radps
        self._prev: tuple[float, np.ndarray] | None = None
        self._still_since = 0.0
        # body-rate change from one count on each wheel, summed in magnitude: (3,)
        self._count_rates = np.abs(kinematics.forward_array(np.eye(4) * self._rad_per_count)).sum(axis=0)

    def reset(self) -> None:
        self._prev = None

    def standstill_bound(self, still_s: float) -> np.ndarray:
        """Largest body rates (vx, vy, wz) consistent with no count on any wheel for ``still_s``."""
        return self._count_rates / max(still_s, 1e-9)

    def update(self, ws: WheelState) -> OdomTwist | OdomReject:
        t = float(ws.stamp)
        counts = np.asarray(ws.encoder_counts, dtype=np.int64)
        if not math.isfinite(t):
            return OdomReject("nonfinite")
        prev = self._prev
        if prev is None:
            self._prev = (t, counts)
            self._still_since = t
            return OdomReject("first")
        t0, c0 = prev
        dt = t - t0
        if dt == 0.0 and np.array_equal(counts, c0):
            return OdomReject("duplicate")  # the same report read twice
        if dt <= 0.0:
            return OdomReject("out_of_order")  # keep the newer reference
        self._prev = (t, counts)
        if dt > self._max_interval:
            self._still_since = t
            return OdomReject("gap")
        delta = counts - c0
        if self._wrap:
            half = self._wrap // 2
            delta = np.mod(delta + half, self._wrap) - half
        twist = self._kin.forward_array(delta * (self._rad_per_count / dt))
        if (math.hypot(twist[0], twist[1]) > self._max_speed or abs(twist[2]) > self._max_wz):
            self._still_since = t
            return OdomReject("implausible")  # a counter reset or corrupt counts
        if delta.any():
            self._still_since = t
        return OdomTwist(t0 + 0.5 * dt, twist, dt, t - self._still_since)
