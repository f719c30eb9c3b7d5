"""A plain pure-pursuit path tracker (the ``astar`` and ``improved`` modes: no DWA).

It steers towards the path point ``lookahead_m`` ahead of the robot's projection. A holonomic base
translates towards it directly while turning to face the direction of travel; a differential base
turns towards it with curvature 2 sin(alpha) / L. Like any path tracker it slows down for the
corners it sees coming (the heading change over the next ``preview_m`` of path), so it neither
cuts them wide nor overshoots. Obstacles are not considered here: the safety layer still stops
the robot before a collision.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.types import Pose2D, Twist2D, wrap_angle
from robotnav.navigation.local_goal import LocalGoalSelector


class PurePursuit:
    def __init__(self, selector: LocalGoalSelector, lookahead_m: float, max_speed_mps: float,
                 max_wz_radps: float, holonomic: bool, *, preview_m: float = 0.6,
                 cross_track_gain_per_s: float = 2.0, heading_gain_per_s: float = 1.5,
                 corner_speed_mps: float = 0.12) -> None:
        """The defaults are :class:`robotnav.navigation.params.NavigationParams`' ``tracker_*``."""
        self.selector = selector
        self.lookahead_m = lookahead_m
        self.max_speed_mps = max_speed_mps
        self.max_wz_radps = max_wz_radps
        self.holonomic = holonomic
        self.preview_m = preview_m
        self.cross_track_gain_per_s = cross_track_gain_per_s
        self.heading_gain_per_s = heading_gain_per_s
        self.corner_speed_mps = corner_speed_mps  # speed through a right-angle corner

    def command(self, pose: Pose2D, speed_limit_mps: float | None = None) -> Twist2D:
        xy = np.array([pose.x, pose.y])
        self.selector.update(xy)
        target = self.selector.point_at(self.selector.progress_m() + self.lookahead_m)
        dx, dy = target[0] - pose.x, target[1] - pose.y
        bearing = math.atan2(dy, dx)
        alpha = wrap_angle(bearing - pose.yaw)
        v = self.max_speed_mps if speed_limit_mps is None else min(self.max_speed_mps, speed_limit_mps)
        v = min(v, self._corner_speed())
        if self.holonomic:
            # follow the path's own tangent and pull back onto it (no corner cutting): the
            # velocity is the tangent at the robot's projection plus a cross-track correction
            s0 = self.selector.progress_m()
            p0 = self.selector.point_at(s0)
            t = self.selector.point_at(s0 + 0.1) - p0
            n = math.hypot(t[0], t[1])
            if n < 1e-9:
                t, n = np.array([dx, dy]), max(math.hypot(dx, dy), 1e-9)
            vel = v * t / n + self.cross_track_gain_per_s * (p0 - xy)
            sp = math.hypot(vel[0], vel[1])
            if sp > v:
                vel *= v / sp
            c, si = math.cos(pose.yaw), math.sin(pose.yaw)
            heading_err = wrap_angle(math.atan2(t[1], t[0]) - pose.yaw)
            wz = max(-self.max_wz_radps, min(self.max_wz_radps, self.heading_gain_per_s * heading_err))
            return Twist2D(c * vel[0] + si * vel[1], -si * vel[0] + c * vel[1], wz)
        dist = max(math.hypot(dx, dy), 1e-6)
        if abs(alpha) > math.pi / 2:  # turn in place towards the path first
            return Twist2D(0.0, 0.0, math.copysign(self.max_wz_radps, alpha))
        wz = v * 2.0 * math.sin(alpha) / dist
        scale = min(1.0, self.max_wz_radps / max(abs(wz), 1e-9))
        return Twist2D(v * scale, 0.0, wz * scale)

    def _corner_speed(self) -> float:
        """The speed allowed by the largest heading change within the preview distance."""
        s0 = self.selector.progress_m()
        pts = self.selector.points_at(s0 + np.linspace(0.0, self.preview_m, 13))
        d = np.diff(pts, axis=0)
        keep = np.hypot(d[:, 0], d[:, 1]) > 1e-6
        if keep.sum() < 2:
            return self.max_speed_mps
        h = np.arctan2(d[keep, 1], d[keep, 0])
        turn = float(np.max(np.abs(wrap_angle(h - h[0]))))
        frac = min(turn / (math.pi / 2), 1.0)
        return self.max_speed_mps + (self.corner_speed_mps - self.max_speed_mps) * frac
