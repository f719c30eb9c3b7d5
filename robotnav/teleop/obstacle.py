"""The nearest obstacle the lidar sees: distance from the robot's centre and bearing, base_link."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robotnav.core.types import LaserScan


@dataclasses.dataclass(frozen=True)
class Nearest:
    distance_m: float
    bearing_rad: float

    def as_dict(self) -> dict:
        return {"distance_m": self.distance_m, "bearing_rad": self.bearing_rad}


def nearest_obstacle(scan: LaserScan | None) -> Nearest | None:
    """The closest valid beam endpoint of ``scan`` (None without a scan or a valid beam)."""
    if scan is None:
        return None
    pts = scan.points_base()
    if not len(pts):
        return None
    d = np.hypot(pts[:, 0], pts[:, 1])
    i = int(np.argmin(d))
    return Nearest(float(d[i]), math.atan2(float(pts[i, 1]), float(pts[i, 0])))
