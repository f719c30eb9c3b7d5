"""Which scan points the static map explains.

A point is explained when it lies within ``threshold_m`` (+ ``per_m`` per metre of range) of a
mapped obstacle. The pose estimate's heading error moves a point sideways, across its own beam,
by ``range * error``: far points on a wall seen at a grazing angle leave the wall although nothing
is there. So a point that fails the plain test is also tried rotated about the sensor by angles up
to ``heading_tolerance_rad`` either way, in steps that move the farthest point by no more than the
threshold; it is explained if any of them lands near the map. An object in front of a wall is not
explained this way: the wall is behind it, along the beam, not beside it. Nor is a point that stands
free along its own beam (the map is farther than the threshold from it at ``_ALONG_M`` in front of it
and behind it too): a wall point that the heading error pushed off the wall stays close to the
wall along the beam, whether it landed in front of the wall or beyond it, while a person walking
beside a wall, seen along it from afar, is where a turned wall point would be but is free all around.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.maps.grid import DistanceField
from robotnav.perception._scan_kernels import explained_turned

_ALONG_M = (-0.2, -0.1, 0.1, 0.2)


def unexplained(field: DistanceField, points: np.ndarray, sensor_xy: np.ndarray, ranges: np.ndarray,
                d_map: np.ndarray, threshold_m: float, per_m: float,
                heading_tolerance_rad: float, max_steps: int = 8) -> np.ndarray:
    """Mask of ``points`` (N, 2, map frame) the map does not explain; ``d_map`` = their distances."""
    thr = threshold_m + per_m * ranges
    out = d_map > thr
    if heading_tolerance_rad <= 0 or not out.any():
        return out
    idx = np.flatnonzero(out)
    rel = points[idx] - sensor_xy
    r_far = float(ranges[idx].max())
    steps = min(max_steps, max(1, math.ceil(heading_tolerance_rad * r_far / threshold_m)))
    angles = np.linspace(heading_tolerance_rad / steps, heading_tolerance_rad, steps)
    angles = np.concatenate([angles, -angles])
    u = rel / np.maximum(ranges[idx], 1e-9)[:, None]
    out[idx] = explained_turned(field, points[idx], sensor_xy, angles, u, np.asarray(_ALONG_M), thr[idx])
    return out
