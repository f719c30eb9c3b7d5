"""INTERIM controller for ``robotnav sim`` until the navigation stack lands (issue 8): delete then.

It is honest about what it knows: it never reads the world. Each cycle it
- dead-reckons the pose from the wheel encoders (mecanum forward kinematics of the angle
  increments) from the known start pose;
- drives straight at the goal with a proportional, speed- and acceleration-limited controller
  (holonomic: translates and holds its heading; differential: turns towards the goal first);
- stops while the newest lidar scan shows something in the swept corridor ahead, or while the
  lidar or the wheel state is stale (a person crossing: it waits; a wall: it waits for ever).
It plans nothing: on a map that needs a detour it stops at the first obstacle on the straight line.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from robotnav.control.kinematics import integrate_twist, kinematics_for
from robotnav.types import Path, Pose2D, Twist2D, wrap_angle

log = logging.getLogger(__name__)


class InterimStack:
    """Dead reckoning + proportional go-to-goal + lidar stop. Built from a StackContext."""

    gain_per_s = 1.2
    yaw_gain_per_s = 2.0

    def __init__(self, ctx) -> None:
        cfg = ctx.config
        g = cfg.geometry
        self.ctx = ctx
        self.kin = kinematics_for(cfg.drive, g.wheel_radius_m, g.lx_m, g.ly_m)
        self.cpr = g.encoder_counts_per_rev
        self.radius = g.footprint_radius_m
        self.lim = cfg.limits
        self.safety = cfg.safety
        self.tol = cfg.navigation.xy_goal_tolerance_m
        self.dt = 1.0 / cfg.loop.rate_hz
        self.goal = np.asarray(ctx.goal_xy, dtype=float)
        self.target_yaw = ctx.start.yaw if ctx.goal_yaw is None else ctx.goal_yaw
        self.estimated_pose: Pose2D = ctx.start
        self.planned_path = Path(np.array([[ctx.start.x, ctx.start.y], self.goal]))
        self.finished = False
        self.status = "starting"
        self._counts: np.ndarray | None = None
        self._scan = None
        self._cmd = np.zeros(3)  # vx, vy, wz last commanded

    def _why_stop(self) -> str | None:
        for drv in (self.ctx.motors, self.ctx.lidar):
            h = drv.health()
            if not h.ok:
                return f"{drv.family}: {h.status}"
        return None

    def _dead_reckon(self) -> None:
        st = self.ctx.motors.latest_state()
        if st is None:
            return
        counts = np.asarray(st.encoder_counts, dtype=float)
        if self._counts is not None:
            dphi = (counts - self._counts) * (2.0 * math.pi / self.cpr)
            self.estimated_pose = integrate_twist(self.estimated_pose, self.kin.forward(dphi), 1.0)
        self._counts = counts

    def _blocked_ahead(self, vx: float, vy: float) -> bool:
        scan = self._scan
        speed = math.hypot(vx, vy)
        if scan is None or speed < 1e-6:
            return False
        pts = scan.points_base()
        u = np.array([vx, vy]) / speed
        along = pts @ u
        lateral = np.abs(pts[:, 0] * u[1] - pts[:, 1] * u[0])
        reach = self.radius + self.safety.stop_margin_m + speed ** 2 / (2 * self.lim.max_ax_mps2) + 0.1
        return bool(np.any((along > 0) & (along < reach) & (lateral < self.radius + self.safety.stop_margin_m)))

    def _stop(self, status: str) -> None:
        if status != self.status:
            log.info("interim stack: %s", status)
        self.status = status
        self._cmd[:] = 0.0
        self.ctx.motors.command(np.zeros(4))

    def cycle(self, now: float | None = None, stages=None) -> None:
        if self.finished:
            self.ctx.motors.stop()
            return
        self._dead_reckon()
        self._scan = self.ctx.lidar.latest_scan()  # read the sensors first: health follows data
        why = self._why_stop()
        if why is not None:
            self._stop(f"stopped: {why}")
            return
        p = self.estimated_pose
        err = self.goal - np.array([p.x, p.y])
        dist = float(np.hypot(*err))
        if dist <= self.tol:
            self._stop("goal reached (dead reckoning)")
            self.finished = True
            return
        lim = self.lim
        speed = min(lim.max_vx_mps, self.gain_per_s * dist)
        c, s = math.cos(p.yaw), math.sin(p.yaw)
        bx, by = (c * err[0] + s * err[1]) / dist, (-s * err[0] + c * err[1]) / dist  # body frame
        if self.kin.holonomic:
            vx, vy = speed * bx, speed * by
            k = 1.0
            if vx > lim.max_vx_mps:
                k = min(k, lim.max_vx_mps / vx)
            if vx < lim.min_vx_mps:
                k = min(k, lim.min_vx_mps / vx)
            if abs(vy) > lim.max_vy_mps:
                k = min(k, lim.max_vy_mps / abs(vy))
            vx, vy = vx * k, vy * k
            wz = self.yaw_gain_per_s * wrap_angle(self.target_yaw - p.yaw)
        else:
            heading = math.atan2(by, bx)
            vx, vy = speed * max(0.0, math.cos(heading)), 0.0
            wz = self.yaw_gain_per_s * heading
        wz = max(-lim.max_wz_radps, min(lim.max_wz_radps, wz))
        if self._blocked_ahead(vx, vy):
            self._stop("waiting: obstacle ahead")
            return
        # acceleration limits per cycle
        want = np.array([vx, vy, wz])
        dmax = np.array([lim.max_ax_mps2, lim.max_ay_mps2, lim.max_alpha_radps2]) * self.dt
        self._cmd = self._cmd + np.clip(want - self._cmd, -dmax, dmax)
        self.status = "driving"
        self.ctx.motors.command(self.kin.inverse(Twist2D(*self._cmd)))
