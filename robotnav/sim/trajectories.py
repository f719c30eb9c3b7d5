"""Prescribed motions of the robot's base (truth given, not simulated): for synthetic sensor
streams and scans that need no physics (:mod:`robotnav.sim.synthetic_scans`,
:mod:`robotnav.sim.streams`).

A trajectory has ``pose_array(t)`` ((..., 3) x, y, yaw wrapped, at any array of times) and
``twist_array(t)`` ((..., 3) body vx, vy, wz), and a ``start`` pose.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from robotnav.core.types import Pose2D, Twist2D, wrap_angle


def _arc(vx: float, vy: float, wz: float, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body-frame displacement after moving along the direction (vx, vy, wz) for ``s`` (vectorised)."""
    th = wz * s
    if abs(wz) < 1e-12:
        return vx * s, vy * s, th
    return (vx * np.sin(th) - vy * (1 - np.cos(th))) / wz, (vx * (1 - np.cos(th)) + vy * np.sin(th)) / wz, th


def _compose(start: Pose2D, dx, dy, dth) -> np.ndarray:
    c0, s0 = math.cos(start.yaw), math.sin(start.yaw)
    return np.stack([start.x + c0 * dx - s0 * dy, start.y + s0 * dx + c0 * dy,
                     wrap_angle(start.yaw + dth)], axis=-1)


class Still:
    """Standing at ``pose``."""

    def __init__(self, pose: Pose2D) -> None:
        self.start = pose
        self._p = pose.as_array()

    def pose_array(self, t) -> np.ndarray:
        return np.broadcast_to(self._p, np.shape(t) + (3,)).copy()

    def twist_array(self, t) -> np.ndarray:
        return np.zeros(np.shape(t) + (3,))


class ConstantTwist:
    """At ``start`` at time ``t0`` and holding the body ``twist`` (before and after): an exact arc."""

    def __init__(self, start: Pose2D, twist: Twist2D, t0: float = 0.0) -> None:
        self.start, self.twist, self.t0 = start, twist, float(t0)

    def pose_array(self, t) -> np.ndarray:
        s = np.asarray(t, dtype=float) - self.t0
        return _compose(self.start, *_arc(self.twist.vx, self.twist.vy, self.twist.wz, s))

    def twist_array(self, t) -> np.ndarray:
        tw = np.array([self.twist.vx, self.twist.vy, self.twist.wz])
        return np.broadcast_to(tw, np.shape(t) + (3,)).copy()


class TwistProfile:
    """A fixed body-twist direction scaled by a trapezoidal speed profile from rest to rest:
    ramp up over ``ramp_s``, cruise, ramp down, then stand still. The path is exact."""

    def __init__(self, start: Pose2D, twist: tuple[float, float, float], ramp_s: float,
                 cruise_s: float) -> None:
        self.start = start
        self.dir = np.asarray(twist, dtype=float)
        self.ramp, self.cruise = ramp_s, cruise_s

    def _s(self, t):  # integral of the speed scale (0 -> 1 -> 0)
        t = np.clip(np.asarray(t, dtype=float), 0.0, 2 * self.ramp + self.cruise)
        r, c = self.ramp, self.cruise
        up = np.minimum(t, r)
        s = up * up / (2 * r)
        s = s + np.clip(t - r, 0.0, c)
        down = np.clip(t - r - c, 0.0, r)
        return s + down - down * down / (2 * r)

    def _scale(self, t):
        t = np.asarray(t, dtype=float)
        r, c = self.ramp, self.cruise
        return np.clip(np.minimum(t / r, (2 * r + c - t) / r), 0.0, 1.0) * (t >= 0)

    def pose_array(self, t) -> np.ndarray:
        vx, vy, wz = (float(v) for v in self.dir)
        return _compose(self.start, *_arc(vx, vy, wz, self._s(t)))

    def twist_array(self, t) -> np.ndarray:
        return self._scale(t)[..., None] * self.dir


class EllipsePatrol:
    """Laps of an ellipse at ``speed_mps`` (smooth start from rest), heading along the path with a
    sinusoidal yaw wobble (so a mecanum base also moves sideways)."""

    def __init__(self, center=(5.0, 3.0), a_m: float = 2.4, b_m: float = 2.1, speed_mps: float = 0.3,
                 wobble_rad: float = 0.4, ramp_s: float = 2.0) -> None:
        self.cx, self.cy = center
        self.a, self.b = a_m, b_m
        self.omega = speed_mps / math.sqrt(0.5 * (a_m * a_m + b_m * b_m))  # mean phase rate
        self.wobble = wobble_rad
        self.ramp = ramp_s

    def _phase(self, t):
        t = np.asarray(t, dtype=float)
        tr = self.ramp
        return np.where(t < tr, self.omega * t * t / (2 * tr), self.omega * (t - tr / 2))

    def pose_array(self, t) -> np.ndarray:
        ph = self._phase(np.maximum(np.asarray(t, dtype=float), 0.0)) - math.pi / 2
        x = self.cx + self.a * np.cos(ph)
        y = self.cy + self.b * np.sin(ph)
        heading = np.arctan2(self.b * np.cos(ph), -self.a * np.sin(ph))
        yaw = wrap_angle(heading + self.wobble * np.sin(2.0 * (ph + math.pi / 2)))
        return np.stack([x, y, yaw], axis=-1)

    def twist_array(self, t) -> np.ndarray:
        return twist_by_difference(self.pose_array, t)

    @property
    def start(self) -> Pose2D:
        return Pose2D(*self.pose_array(0.0))


def twist_by_difference(pose_fn: Callable, t, h: float = 1e-5) -> np.ndarray:
    """Body twist of a pose function by central differences."""
    t = np.asarray(t, dtype=float)
    a, b = pose_fn(t - h), pose_fn(t + h)
    mid = pose_fn(t)
    dxw = (b[..., 0] - a[..., 0]) / (2 * h)
    dyw = (b[..., 1] - a[..., 1]) / (2 * h)
    wz = wrap_angle(b[..., 2] - a[..., 2]) / (2 * h)
    c, s = np.cos(mid[..., 2]), np.sin(mid[..., 2])
    return np.stack([c * dxw + s * dyw, -s * dxw + c * dyw, wz], axis=-1)
