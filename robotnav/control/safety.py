"""The safety layer, always on, between the controller and the motors.

It clamps the commanded twist to the velocity and acceleration limits, stops the robot within the
same cycle when the raw scan shows an obstacle in the stop zone along the direction of motion,
and stops it when its inputs are stale or localisation has failed. Every stop is counted by cause
and logged once when it starts and once when motion resumes.

Stop zone: the points of the raw scan (base_link) within ``footprint_radius_m + stop_margin_m +
braking distance`` of the robot centre and in the half-plane of the motion direction. The braking
distance ``v^2 / (2 a_max)`` is added so that the robot, decelerating at its limit, comes to rest
before the footprint touches the obstacle.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math

import numpy as np

from robotnav.control import _safety_kernel
from robotnav.core.types import ZERO_TWIST, BeamTrig, LaserScan, Twist2D

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class SafetyDecision:
    twist: Twist2D
    stopped: bool
    cause: str = ""


class SafetyLayer:
    def __init__(self, limits, footprint_radius_m: float, stop_margin_m: float,
                 control_period_s: float, holonomic: bool = True) -> None:
        self.limits = limits
        self.footprint_radius_m = float(footprint_radius_m)
        self.stop_margin_m = float(stop_margin_m)
        self.dt = float(control_period_s)
        self.holonomic = holonomic
        self._last = ZERO_TWIST
        self._active_cause = ""
        self.stops: collections.Counter[str] = collections.Counter()
        self._trig = BeamTrig()  # the beams' cos and sin, kept from one scan to the next
        _safety_kernel.warm_up()  # compiled once per machine (``robotnav warmup``), loaded after

    @property
    def last_command(self) -> Twist2D:
        return self._last

    def clamp(self, twist: Twist2D) -> Twist2D:
        """Velocity limits, then acceleration limits relative to the previous command."""
        lim = self.limits
        vx = min(max(twist.vx, lim.min_vx_mps), lim.max_vx_mps)
        vy = min(max(twist.vy, -lim.max_vy_mps), lim.max_vy_mps) if self.holonomic else 0.0
        wz = min(max(twist.wz, -lim.max_wz_radps), lim.max_wz_radps)
        p = self._last
        vx = _approach(p.vx, vx, lim.max_ax_mps2 * self.dt)
        vy = _approach(p.vy, vy, lim.max_ay_mps2 * self.dt)
        wz = _approach(p.wz, wz, lim.max_alpha_radps2 * self.dt)
        return Twist2D(vx, vy, wz)

    def obstacle_in_stop_zone(self, twist: Twist2D, scan: LaserScan | None) -> bool:
        """Whether a valid beam of ``scan`` ends in the stop zone: nearer to the robot's centre
        than ``footprint_radius_m + stop_margin_m + v^2 / (2 a_max)``, in front of the motion and
        within the footprint's lateral extent (``footprint_radius_m + stop_margin_m``) of it.
        The endpoints are ``scan.points_base()``'s, beam by beam in one compiled loop."""
        speed = math.hypot(twist.vx, twist.vy)
        if scan is None or speed < 1e-3:
            return False  # rotating in place cannot hit anything with a circular footprint
        cos_a, sin_a = self._trig(scan.angles)
        a = max(self.limits.max_ax_mps2, 1e-6)
        zone = self.footprint_radius_m + self.stop_margin_m + speed * speed / (2 * a)
        m = scan.mount
        return _safety_kernel.hit(np.ascontiguousarray(scan.ranges, dtype=np.float64), cos_a, sin_a,
                                  float(scan.range_min), float(scan.range_max), m.x, m.y, math.cos(m.yaw),
                                  math.sin(m.yaw), twist.vx / speed, twist.vy / speed, zone,
                                  self.footprint_radius_m + self.stop_margin_m)

    def filter(self, twist: Twist2D, *, scan: LaserScan | None, inputs_fault: str = "") -> SafetyDecision:
        """The twist to send this cycle. ``inputs_fault`` names a stale/failed input ('' if none)."""
        if not all(math.isfinite(v) for v in (twist.vx, twist.vy, twist.wz)):
            return self._stop("non-finite command")
        if inputs_fault:
            return self._stop(inputs_fault)
        out = self.clamp(twist)
        if self.obstacle_in_stop_zone(out, scan):
            return self._stop("obstacle in stop zone")
        if self._active_cause:
            log.info("safety: motion resumes (was: %s)", self._active_cause)
            self._active_cause = ""
        self._last = out
        return SafetyDecision(out, False)

    def _stop(self, cause: str) -> SafetyDecision:
        # one stop per episode of a cause: the details (ages, distances) change every cycle
        if _cause_key(cause) != _cause_key(self._active_cause):
            log.warning("safety stop: %s", cause)
            self.stops[_cause_key(cause)] += 1
        self._active_cause = cause
        self._last = ZERO_TWIST
        return SafetyDecision(ZERO_TWIST, True, cause)

    def stop_counts(self) -> dict[str, int]:
        return dict(self.stops)


def _cause_key(cause: str) -> str:
    return cause.split(":")[0].strip()


def _approach(cur: float, target: float, step: float) -> float:
    if target > cur + step:
        return cur + step
    if target < cur - step:
        return cur - step
    return target
