"""Magnetometer yaw from a hard/soft-iron calibration.

Calibrated field ``m = S (raw - b)`` in base_link (x forward, y left, z up, the robot level).
Magnetic north lies at ``map_north_rad`` in the map frame, so the horizontal field seen from the
robot points at ``map_north_rad - yaw``: ``yaw = map_north_rad - atan2(m_y, m_x)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robotnav.localization.params import MagnetometerParams


@dataclass(frozen=True)
class MagCalibration:
    hard_iron_T: np.ndarray          # (3,)
    soft_iron: np.ndarray            # (3, 3)
    map_north_rad: float = 0.0
    field_norm_T: float | None = None
    max_norm_deviation: float = 0.25

    @classmethod
    def from_params(cls, p: MagnetometerParams) -> MagCalibration | None:
        if not p.calibrated:
            return None
        return cls(np.asarray(p.hard_iron_T, dtype=float), np.asarray(p.soft_iron, dtype=float).reshape(3, 3),
                   p.map_north_rad, p.field_norm_T, p.max_norm_deviation)

    def yaw(self, raw_T) -> tuple[float | None, str]:
        """(yaw, "") or (None, reason) for a raw sample."""
        raw = np.asarray(raw_T, dtype=float)
        if raw.shape != (3,) or not np.all(np.isfinite(raw)):
            return None, "nonfinite"
        m = self.soft_iron @ (raw - self.hard_iron_T)
        horiz = math.hypot(m[0], m[1])
        if horiz <= 0.0:
            return None, "no_horizontal_field"
        if self.field_norm_T is not None:
            dev = abs(float(np.linalg.norm(m)) / self.field_norm_T - 1.0)
            if dev > self.max_norm_deviation:
                return None, "disturbed"
        return math.remainder(self.map_north_rad - math.atan2(m[1], m[0]), 2.0 * math.pi), ""
