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
