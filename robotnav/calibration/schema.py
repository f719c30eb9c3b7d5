"""The calibration file ``robotnav calibrate`` writes and a robot config loads (``calibration:``).

One YAML file with a section per tool (each optional), every estimate with a ``_std`` twin (its
standard deviation; ``null`` where the quantity cannot be observed) and where and when it was
measured::

    odometry:
      wheel_radius_m: 0.04996
      wheel_radius_m_std: 3.1e-05
      lever_m: 0.2021
      lever_m_std: 0.0004
      strafe_slip: 0.004          # 1 - (true sideways travel / encoder sideways travel)
      strafe_slip_std: 0.003
      measured: {tool: odometry, at: '2026-12-16T21:10:00+00:00', host: pi, config: config/robot.yaml,
                 map: lab, initial_pose: [1.0, 1.0, 0.0], radius_m: 0.5}
    lidar:
      mount_x_m: 0.012
      ...
    imu:
      gyro_bias_radps: [0.0021, -0.0009, 0.0040]
      mag_hard_iron_uT: [6.0, -3.0, null]     # null: not observable on a robot that only yaws
      mag_soft_iron: [[...], [...], [...]]    # the correction: field = soft_iron @ (raw - hard_iron)
      unobservable: [...]

In a robot config, ``calibration: {file: PATH}`` (relative to the config) loads such a file, or the
same sections are written inline under ``calibration:``.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Any

from robotnav.core.configschema import Context, load_file, load_section, param
from robotnav.core.errors import ConfigError

Vec3 = tuple[float, float, float]
OptVec3 = tuple[float | None, float | None, float | None]
Mat3 = tuple[Vec3, Vec3, Vec3]
OptMat3 = tuple[OptVec3, OptVec3, OptVec3]
IDENTITY3: Mat3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclasses.dataclass(frozen=True)
class Measured:
    """Where and when a calibration was measured."""

    tool: str | None = None
    at: str | None = param(None, doc="ISO 8601 time, UTC")
    host: str | None = None
    config: str | None = None
    map: str | None = None
    initial_pose: Vec3 | None = None
    radius_m: float | None = param(None, ge=0)
    notes: str | None = None


@dataclasses.dataclass(frozen=True)
class OdometryCalibration:
    wheel_radius_m: float = param(ge=0.005, le=0.5)
    wheel_radius_m_std: float | None = param(None, ge=0)
    lever_m: float | None = param(None, ge=0.02, le=4.0, doc="lx + ly")
    lever_m_std: float | None = param(None, ge=0)
    strafe_slip: float | None = param(None, ge=-1.0, le=1.0)
    strafe_slip_std: float | None = param(None, ge=0)
    measured: Measured = dataclasses.field(default_factory=Measured)


@dataclasses.dataclass(frozen=True)
class LidarCalibration:
    mount_x_m: float = param(ge=-5.0, le=5.0)
    mount_y_m: float = param(ge=-5.0, le=5.0)
    mount_yaw_rad: float = param(ge=-3.141592653589793, le=3.141592653589793)
    mount_x_m_std: float | None = param(None, ge=0)
    mount_y_m_std: float | None = param(None, ge=0)
    mount_yaw_rad_std: float | None = param(None, ge=0)
    measured: Measured = dataclasses.field(default_factory=Measured)


@dataclasses.dataclass(frozen=True)
class ImuCalibrationSection:
    gyro_bias_radps: OptVec3 = (None, None, None)
    gyro_bias_radps_std: OptVec3 = (None, None, None)
    accel_bias_mps2: OptVec3 = (None, None, None)
    accel_bias_mps2_std: OptVec3 = (None, None, None)
    mag_hard_iron_uT: OptVec3 = (None, None, None)
    mag_hard_iron_uT_std: OptVec3 = (None, None, None)
    mag_soft_iron: Mat3 = param(IDENTITY3, ge=-10.0, le=10.0,
                                doc="the correction: field = soft_iron @ (raw - hard_iron)")
    mag_soft_iron_std: OptMat3 = ((None, None, None), (None, None, None), (None, None, None))
    unobservable: tuple[str, ...] = param((), max_items=64)
    measured: Measured = dataclasses.field(default_factory=Measured)


@dataclasses.dataclass(frozen=True)
class CalibrationData:
    odometry: OdometryCalibration | None = None
    lidar: LidarCalibration | None = None
    imu: ImuCalibrationSection | None = None


@dataclasses.dataclass(frozen=True)
class CalibrationSection:
    """A robot config's ``calibration``: ``{file: PATH}`` or the file's sections inline."""

    data: CalibrationData = dataclasses.field(default_factory=CalibrationData)
    file: pathlib.Path | None = None

    @classmethod
    def from_config(cls, data: Any, ctx: Context, prefix: str) -> CalibrationSection:
        if data is None:
            return cls()
        if isinstance(data, dict) and "file" in data:
            if len(data) != 1:
                others = ", ".join(sorted(str(k) for k in data if k != "file"))
                raise ConfigError(ctx.source, prefix, "either file: PATH or the sections inline, not both",
                                  others)
            path = load_section(_FileRef, data, ctx, prefix).file
            return cls(load_calibration_file(path), path)
        return cls(load_section(CalibrationData, data, ctx, prefix))


@dataclasses.dataclass(frozen=True)
class _FileRef:
    file: pathlib.Path


def load_calibration_file(path: str | pathlib.Path) -> CalibrationData:
    """Read and validate a calibration file (ConfigError naming the file and key)."""
    return load_file(CalibrationData, path)
