"""Configuration of the simulated world's physics (section ``sim`` of a robot config).

Only the simulator reads it; on the robot the section is absent and its defaults are unused.
"""

from __future__ import annotations

import dataclasses

from robotnav.core.configschema import param


@dataclasses.dataclass(frozen=True)
class SimParams:
    physics_rate_hz: float = param(100.0, ge=100.0, le=2000.0, doc="robot physics step rate")
    motor_time_constant_s: float = param(0.05, ge=0.0, le=5.0, doc="first-order lag of each wheel (0 = none)")
    max_wheel_accel_radps2: float = param(60.0, gt=0.0, le=10000.0, doc="wheel acceleration saturation")
    wheel_slip_std: float = param(0.02, ge=0.0, lt=0.5,
                                  doc="relative wheel-ground slip noise (std of the ratio)")
    wheel_slip_corr_s: float = param(0.3, gt=0.0, le=60.0, doc="correlation time of the slip noise")
    pose_history_s: float = param(2.0, ge=0.5, le=30.0, doc="true-pose history kept for skewed lidar scans")
    truth: SimTruth = dataclasses.field(default_factory=lambda: SimTruth())


Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


@dataclasses.dataclass(frozen=True)
class SimTruth:
    """The simulated robot as it really is (section ``sim.truth``), where it differs from what the
    stack believes (the robot config). A key left out (None) equals the robot config: the geometry
    section, the lidar driver's mount, the simulated IMU driver's biases and distortion."""

    wheel_radius_m: float | None = param(None, ge=0.005, le=0.5)
    lx_m: float | None = param(None, ge=0.01, le=2.0)
    ly_m: float | None = param(None, ge=0.01, le=2.0)
    lidar_mount_x_m: float | None = param(None, ge=-5.0, le=5.0)
    lidar_mount_y_m: float | None = param(None, ge=-5.0, le=5.0)
    lidar_mount_yaw_rad: float | None = param(None, ge=-3.141592653589793, le=3.141592653589793)
    gyro_bias_radps: Vec3 | None = param(None, ge=-1.0, le=1.0)
    accel_bias_mps2: Vec3 | None = param(None, ge=-5.0, le=5.0)
    mag_hard_iron_uT: Vec3 | None = param(None, ge=-1000.0, le=1000.0)
    mag_soft_iron: Mat3 | None = param(None, ge=-10.0, le=10.0,
                                       doc="the distortion (raw = soft_iron @ field + hard_iron), 3 x 3")

    def pick(self, name: str, believed):
        """The true value of ``name``: this section's, else the believed one."""
        v = getattr(self, name)
        return believed if v is None else v
