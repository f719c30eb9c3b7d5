"""Vectorised ray casting on a distance field (sphere tracing): all beams at once.

Each iteration advances every unfinished ray by the clearance at its tip, which can never step
through an obstacle; rays stop when the clearance drops below ``hit_eps_m`` or they pass
``max_range_m``. The result is the distance to the first blocked cell centre region, accurate to
about half a cell.
"""

from __future__ import annotations

import numpy as np

from robotnav.maps.grid import DistanceField


def raycast(field: DistanceField, origin_xy, angles: np.ndarray, max_range_m: float,
            hit_eps_m: float | None = None, max_iter: int = 200) -> np.ndarray:
    """Ranges (m) from ``origin_xy`` (shape (2,) or (N, 2)) along ``angles`` (N,); inf = no hit."""
    angles = np.asarray(angles, dtype=float)
    origin = np.broadcast_to(np.asarray(origin_xy, dtype=float), angles.shape + (2,))
    eps = 0.5 * field.resolution if hit_eps_m is None else hit_eps_m
    dirs = np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    t = np.zeros(angles.shape)
    active = np.ones(angles.shape, dtype=bool)
    hit = np.zeros(angles.shape, dtype=bool)
    idx = np.arange(angles.size)
    for _ in range(max_iter):
        if not idx.size:
            break
        tip = origin[idx] + dirs[idx] * t[idx, None]
        d = field.distance_at(tip)
        h = d < eps
        hit[idx[h]] = True
        t[idx[~h]] += np.maximum(d[~h], eps) - 0.5 * eps
        keep = ~h & (t[idx] <= max_range_m)
        active[idx[~keep]] = False
        idx = idx[keep]
    return np.where(hit & (t <= max_range_m), t, np.inf)
