"""Whether the localiser's estimate can be trusted: ``healthy`` is False, with a reason, when the
state is not finite, the wheels have been silent for ``odom_timeout_s``, the position or yaw
uncertainty exceeds its limit, or (with scan matching on) no scan has matched for
``scan_match_timeout_s``."""

from __future__ import annotations

import math

import numpy as np

from robotnav.localization.ekf import YAW
from robotnav.localization.params import LocalizationParams


def position_std(P: np.ndarray) -> float:
    """Square root of the larger eigenvalue of the position block (closed form for 2x2)."""
    a, b, c = float(P[0, 0]), float(P[0, 1]), float(P[1, 1])
    lam = 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)
    return math.sqrt(lam) if lam > 0.0 else 0.0


def yaw_std(P: np.ndarray) -> float:
    return math.sqrt(max(float(P[YAW, YAW]), 0.0))


class HealthMonitor:
    def __init__(self, params: LocalizationParams, scan_matching: bool, t: float) -> None:
        self.p = params
        self.scan_matching = scan_matching
        self.reset(t)

    def reset(self, t: float) -> None:
        self.last_odom_t = t       # the newest wheel report heard (fused, or the first / a gap)
        self.last_scan_ok_t = t    # the newest accepted scan match
        self.last_scan_reason = ""  # why the last scan was not used

    def wheels_heard(self, t: float) -> None:
        self.last_odom_t = max(self.last_odom_t, t)

    def scan_accepted(self, t: float) -> None:
        self.last_scan_ok_t = max(self.last_scan_ok_t, t)

    def scan_not_used(self, reason: str) -> None:
        self.last_scan_reason = reason

    def check(self, x: np.ndarray, P: np.ndarray, t: float) -> tuple[bool, str]:
        p = self.p
        if not (np.isfinite(x).all() and np.isfinite(P).all()):
            return False, "state is not finite"
        quiet = t - self.last_odom_t
        if quiet > p.odom_timeout_s:
            return False, f"no wheel odometry for {quiet:.2f} s (limit {p.odom_timeout_s:g} s)"
        std_m = position_std(P)
        if std_m > p.max_position_std_m:
            return False, f"position uncertainty {std_m:.3f} m > {p.max_position_std_m:g} m"
        std_rad = yaw_std(P)
        if std_rad > p.max_yaw_std_rad:
            return False, f"yaw uncertainty {std_rad:.3f} rad > {p.max_yaw_std_rad:g} rad"
        if self.scan_matching:
            since = t - self.last_scan_ok_t
            if since > p.scan_match_timeout_s:
                why = f" (last: {self.last_scan_reason})" if self.last_scan_reason else ""
                return False, f"no scan match accepted for {since:.1f} s{why}"
        return True, ""
