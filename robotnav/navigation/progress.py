"""Stuck and flip-flop detection.

``ProgressChecker`` fires when the robot has not moved ``min_m`` within ``window_s`` (Nav2's
SimpleProgressChecker). ``OscillationDamper`` detects a flip-flop between opposite commands (the
sign of a velocity component reversing again and again within a window) and damps it by holding
the earlier direction at reduced magnitude for a while.
"""

from __future__ import annotations

import collections
import math

from robotnav.core.types import Twist2D


class ProgressChecker:
    def __init__(self, window_s: float, min_m: float) -> None:
        self.window_s, self.min_m = window_s, min_m
        self._anchor: tuple[float, float, float] | None = None  # (t, x, y)

    def reset(self, t: float, x: float, y: float) -> None:
        self._anchor = (t, x, y)

    def stuck(self, t: float, x: float, y: float) -> bool:
        if self._anchor is None:
            self.reset(t, x, y)
            return False
        t0, x0, y0 = self._anchor
        if math.hypot(x - x0, y - y0) >= self.min_m:
            self.reset(t, x, y)
            return False
        return t - t0 >= self.window_s


class OscillationDamper:
    COMPONENTS = ("vx", "vy", "wz")

    def __init__(self, window_s: float, flips: int, hold_s: float, *, deadband_mps: float = 0.03,
                 deadband_radps: float = 0.15, damped_fraction: float = 0.5) -> None:
        """The defaults are :class:`robotnav.navigation.params.NavigationParams`' ``oscillation_*``:
        a component below its deadband has no direction; while damping it keeps ``damped_fraction``
        of its magnitude."""
        self.window_s, self.flips, self.hold_s = window_s, flips, hold_s
        self.thresholds = {"vx": deadband_mps, "vy": deadband_mps, "wz": deadband_radps}
        self.damped_fraction = damped_fraction
        # per component, in COMPONENTS' order (lists, not dicts by name: this runs every cycle)
        self._deadband = [self.thresholds[c] for c in self.COMPONENTS]
        self._last_sign = [0, 0, 0]
        self._flip_times: list[collections.deque[float]] = [collections.deque() for _ in self.COMPONENTS]
        self._hold_until = [-math.inf] * 3
        self._held_sign = [0, 0, 0]
        self.detections = 0

    def apply(self, t: float, twist: Twist2D) -> Twist2D:
        out = [twist.vx, twist.vy, twist.wz]
        for i in range(3):
            v = out[i]
            sign = 0 if abs(v) < self._deadband[i] else (1 if v > 0 else -1)
            if t < self._hold_until[i]:
                # while damping: never reverse, and go at reduced magnitude
                out[i] = self.damped_fraction * v if sign in (0, self._held_sign[i]) else 0.0
                continue
            q = self._flip_times[i]
            last = self._last_sign[i]
            if sign and last and sign != last:
                q.append(t)
            while q and t - q[0] > self.window_s:
                q.popleft()
            if len(q) >= self.flips:
                self.detections += 1
                self._hold_until[i] = t + self.hold_s
                self._held_sign[i] = last
                q.clear()
                out[i] = 0.0
                continue
            if sign:
                self._last_sign[i] = sign
        return Twist2D(out[0], out[1], out[2])
