"""IMU calibration: gyro bias, accelerometer offset and scale, magnetometer hard and soft iron.

Loaded from a YAML file with :mod:`robotnav.core.configschema` (one-line errors naming file and key).
All terms are in the chip's accelerometer/gyroscope frame and SI units, applied before the mount
rotation::

    gyro  = raw_gyro - gyro_bias_radps
    accel = (raw_accel - accel_offset_mps2) * accel_scale
    mag   = mag_soft_iron @ (raw_mag - mag_hard_iron_T)

Example file (every key optional; the calibration tools that write it come later)::

    gyro_bias_radps: [0.0012, -0.0004, 0.0009]
    accel_offset_mps2: [0.05, -0.02, 0.11]
    accel_scale: [1.001, 0.998, 1.003]
    mag_hard_iron_T: [1.2e-6, -3.4e-6, 0.8e-6]
    mag_soft_iron: [[1.02, 0.01, 0.0], [0.01, 0.98, 0.0], [0.0, 0.0, 1.0]]
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from robotnav.core.configschema import Invalid, load_file, param

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]
IDENTITY3: Mat3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclasses.dataclass(frozen=True)
class ImuCalibration:
    gyro_bias_radps: Vec3 = (0.0, 0.0, 0.0)
    accel_offset_mps2: Vec3 = (0.0, 0.0, 0.0)
    accel_scale: Vec3 = param((1.0, 1.0, 1.0), gt=0, doc="per-axis scale factors")
    mag_hard_iron_T: Vec3 = (0.0, 0.0, 0.0)
    mag_soft_iron: Mat3 = IDENTITY3
    # the terms as arrays, set in __post_init__ (not config keys)
    _gb: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    _ao: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    _as: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    _mh: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)
    _ms: np.ndarray = dataclasses.field(init=False, repr=False, compare=False)

    def check(self) -> None:
        det = float(np.linalg.det(np.asarray(self.mag_soft_iron)))
        if not det > 1e-6:
            raise Invalid("mag_soft_iron", "an invertible 3x3 matrix without reflection (determinant > 0)",
                          f"determinant {det:.3g}")

    def __post_init__(self) -> None:
        object.__setattr__(self, "_gb", np.asarray(self.gyro_bias_radps, dtype=float))
        object.__setattr__(self, "_ao", np.asarray(self.accel_offset_mps2, dtype=float))
        object.__setattr__(self, "_as", np.asarray(self.accel_scale, dtype=float))
        object.__setattr__(self, "_mh", np.asarray(self.mag_hard_iron_T, dtype=float))
        object.__setattr__(self, "_ms", np.asarray(self.mag_soft_iron, dtype=float))

    def gyro(self, raw: np.ndarray) -> np.ndarray:
        return raw - self._gb

    def accel(self, raw: np.ndarray) -> np.ndarray:
        return (raw - self._ao) * self._as

    def mag(self, raw: np.ndarray) -> np.ndarray:
        return self._ms @ (raw - self._mh)


NO_CALIBRATION = ImuCalibration()


def load_calibration(path: str | pathlib.Path) -> ImuCalibration:
    """Read and validate a calibration YAML file (ConfigError on any problem)."""
    return load_file(ImuCalibration, path)
