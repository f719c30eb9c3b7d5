"""A plain pure-pursuit path tracker (the ``astar`` and ``improved`` modes: no DWA).

It steers towards the path point ``lookahead_m`` ahead of the robot's projection. A holonomic base
translates towards it directly while turning to face the direction of travel; a differential base
turns towards it with curvature 2 sin(alpha) / L. Obstacles are not considered here: the safety
layer still stops the robot before a collision.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.navigation.local_goal import LocalGoalSelector
from robotnav.types import Pose2D, Twist2D, wrap_angle


class PurePursuit:
    def __init__(self, selector: LocalGoalSelector, lookahead_m: float, max_speed_mps: float,
                 max_wz_radps: float, holonomic: bool) -> None:
        self.selector = selector
        self.lookahead_m = lookahead_m
        self.max_speed_mps = max_speed_mps
        self.max_wz_radps = max_wz_radps
        self.holonomic = holonomic

    def command(self, pose: Pose2D, speed_limit_mps: float | None = None) -> Twist2D:
        xy = np.array([pose.x, pose.y])
        self.selector.update(xy)
        target = self.selector.point_at(self.selector.progress_m() + self.lookahead_m)
        dx, dy = target[0] - pose.x, target[1] - pose.y
        bearing = math.atan2(dy, dx)
        alpha = wrap_angle(bearing - pose.yaw)
        v = self.max_speed_mps if speed_limit_mps is None else min(self.max_speed_mps, speed_limit_mps)
        if self.holonomic:
            wz = max(-self.max_wz_radps, min(self.max_wz_radps, 1.5 * alpha))
            return Twist2D(v * math.cos(alpha), v * math.sin(alpha), wz)
        dist = max(math.hypot(dx, dy), 1e-6)
        if abs(alpha) > math.pi / 2:  # turn in place towards the path first
            return Twist2D(0.0, 0.0, math.copysign(self.max_wz_radps, alpha))
        wz = v * 2.0 * math.sin(alpha) / dist
        scale = min(1.0, self.max_wz_radps / max(abs(wz), 1e-9))
        return Twist2D(v * scale, 0.0, wz * scale)
