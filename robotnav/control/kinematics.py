"""Drive kinematics: body twist ↔ wheel speeds, and a pose moved by a twist. One module for the
controller, the simulator and the motor driver.

Mecanum (X-configuration rollers, wheels in WHEEL_ORDER = FL, FR, RL, RR), with ``L = lx + ly``:

    w_fl = (vx - vy - L wz) / r        vx = r (w_fl + w_fr + w_rl + w_rr) / 4
    w_fr = (vx + vy + L wz) / r        vy = r (-w_fl + w_fr + w_rl - w_rr) / 4
    w_rl = (vx + vy - L wz) / r        wz = r (-w_fl + w_fr - w_rl + w_rr) / (4 L)
    w_rr = (vx - vy + L wz) / r

Differential (unicycle, vy = 0): left wheels (FL, RL) at (vx - wz b)/r, right wheels at
(vx + wz b)/r, where b = ly is half the track.

:func:`integrate_twist` moves a pose by a body twist (vx, vy, wz) held for dt along the exact arc.
The paper's eq. 6 is the straight-line (Euler) version of that step, for small dt; as printed,
its y line has the sign of the vy term wrong (it must be ``+ vy dt cos(theta)``, as here).

This module does *not* implement the paper's eqs. 7-9. Those are a car-like (kinematic bicycle)
model: pose q = [x, y, theta, phi] with a front-wheel steering angle phi and body length L,
inputs u = [v, omega] (speed and steering rate), theta' = v tan(phi) / L, phi' = omega. Neither
drive here has a steering angle or a wheelbase in that sense: the mecanum base is holonomic and
takes (vx, vy, wz) directly, so the DWA samples wz itself. The bicycle's motion for a given
(v, phi) is the special case vx = v, vy = 0, wz = v tan(phi) / L of the twist used here, which
either drive can follow; the steering-rate limit of eq. 9 has no counterpart (the yaw
acceleration limit of the dynamic window plays its part).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from robotnav.core.types import Pose2D, Twist2D, wrap_angle


@dataclass(frozen=True)
class MecanumKinematics:
    wheel_radius_m: float
    lx_m: float
    ly_m: float
    # the two matrices, set in __post_init__
    _inv: np.ndarray = field(init=False, repr=False, compare=False)
    _fwd: np.ndarray = field(init=False, repr=False, compare=False)

    holonomic = True

    def __post_init__(self) -> None:
        r, L = self.wheel_radius_m, self.lx_m + self.ly_m
        inv = np.array([[1, -1, -L], [1, 1, L], [1, 1, -L], [1, -1, L]], dtype=float) / r
        fwd = np.array([[1, 1, 1, 1], [-1, 1, 1, -1], [-1 / L, 1 / L, -1 / L, 1 / L]]) * (r / 4)
        object.__setattr__(self, "_inv", inv)
        object.__setattr__(self, "_fwd", fwd)

    def inverse(self, twist: Twist2D) -> np.ndarray:
        """Wheel speeds (rad/s, WHEEL_ORDER) that produce ``twist``."""
        return self._inv @ np.array([twist.vx, twist.vy, twist.wz])

    def inverse_array(self, v: np.ndarray) -> np.ndarray:
        """Vectorised inverse: ``v[..., 3]`` (vx, vy, wz) → ``[..., 4]`` wheel speeds."""
        return np.asarray(v, dtype=float) @ self._inv.T

    def forward(self, wheel_speeds_radps) -> Twist2D:
        """Body twist from four wheel speeds (least squares for the mecanum's 4→3 map)."""
        vx, vy, wz = self._fwd @ np.asarray(wheel_speeds_radps, dtype=float)
        return Twist2D(vx, vy, wz)

    def forward_array(self, w: np.ndarray) -> np.ndarray:
        return np.asarray(w, dtype=float) @ self._fwd.T


@dataclass(frozen=True)
class DifferentialKinematics:
    """Unicycle model: forward speed and yaw rate only (vy is always 0)."""

    wheel_radius_m: float
    ly_m: float
    lx_m: float = 0.0

    holonomic = False

    def inverse(self, twist: Twist2D) -> np.ndarray:
        r, b = self.wheel_radius_m, self.ly_m
        left = (twist.vx - twist.wz * b) / r
        right = (twist.vx + twist.wz * b) / r
        return np.array([left, right, left, right])

    def inverse_array(self, v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        r, b = self.wheel_radius_m, self.ly_m
        left = (v[..., 0] - v[..., 2] * b) / r
        right = (v[..., 0] + v[..., 2] * b) / r
        return np.stack([left, right, left, right], axis=-1)

    def forward(self, wheel_speeds_radps) -> Twist2D:
        w = np.asarray(wheel_speeds_radps, dtype=float)
        left, right = (w[0] + w[2]) / 2, (w[1] + w[3]) / 2
        r, b = self.wheel_radius_m, self.ly_m
        return Twist2D(r * (left + right) / 2, 0.0, r * (right - left) / (2 * b))

    def forward_array(self, w: np.ndarray) -> np.ndarray:
        w = np.asarray(w, dtype=float)
        left, right = (w[..., 0] + w[..., 2]) / 2, (w[..., 1] + w[..., 3]) / 2
        r, b = self.wheel_radius_m, self.ly_m
        return np.stack([r * (left + right) / 2, np.zeros_like(left), r * (right - left) / (2 * b)], axis=-1)


def kinematics_for(drive: str, wheel_radius_m: float, lx_m: float, ly_m: float):
    """The kinematics object for a config's ``drive``."""
    if drive == "mecanum":
        return MecanumKinematics(wheel_radius_m, lx_m, ly_m)
    if drive == "differential":
        return DifferentialKinematics(wheel_radius_m, ly_m, lx_m)
    raise ValueError(f"unknown drive {drive!r}")


def body_arc(vx: float, vy: float, wz: float, dt: float) -> tuple[float, float]:
    """Displacement (in the starting body frame) after holding a constant body twist for ``dt``:
    the exact arc, plain floats (the simulator calls it every physics step)."""
    if abs(wz) < 1e-9:
        return vx * dt, vy * dt
    s, c = math.sin(wz * dt), math.cos(wz * dt)
    return (vx * s - vy * (1.0 - c)) / wz, (vx * (1.0 - c) + vy * s) / wz


def integrate_twist(pose: Pose2D, twist: Twist2D, dt: float) -> Pose2D:
    """Exact pose after holding a constant body twist for ``dt`` (arc, not straight-line, motion)."""
    wz = twist.wz
    th = pose.yaw
    dx_b, dy_b = body_arc(twist.vx, twist.vy, wz, dt)
    ct, st = math.cos(th), math.sin(th)
    return Pose2D(pose.x + ct * dx_b - st * dy_b, pose.y + st * dx_b + ct * dy_b, wrap_angle(th + wz * dt))
