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
    THRESHOLDS = {"vx": 0.03, "vy": 0.03, "wz": 0.15}

    def __init__(self, window_s: float, flips: int, hold_s: float) -> None:
        self.window_s, self.flips, self.hold_s = window_s, flips, hold_s
        self._last_sign = {c: 0 for c in self.COMPONENTS}
        self._flip_times: dict[str, collections.deque[float]] = {c: collections.deque() for c in self.COMPONENTS}
        self._hold_until = {c: -math.inf for c in self.COMPONENTS}
        self._held_sign = {c: 0 for c in self.COMPONENTS}
        self.detections = 0

    def apply(self, t: float, twist: Twist2D) -> Twist2D:
        out = {}
        for c in self.COMPONENTS:
            v = getattr(twist, c)
            sign = 0 if abs(v) < self.THRESHOLDS[c] else (1 if v > 0 else -1)
            if t < self._hold_until[c]:
                # while damping: never reverse, and go at half magnitude
                out[c] = 0.5 * v if sign in (0, self._held_sign[c]) else 0.0
                continue
            q = self._flip_times[c]
            if sign and self._last_sign[c] and sign != self._last_sign[c]:
                q.append(t)
            while q and t - q[0] > self.window_s:
                q.popleft()
            if len(q) >= self.flips:
                self.detections += 1
                self._hold_until[c] = t + self.hold_s
                self._held_sign[c] = self._last_sign[c]
                q.clear()
                out[c] = 0.0
                continue
            if sign:
                self._last_sign[c] = sign
            out[c] = v
        return Twist2D(out["vx"], out["vy"], out["wz"])
