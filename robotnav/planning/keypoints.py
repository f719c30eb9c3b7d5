"""Key points of a path: drop collinear points, then shortcut by line of sight."""

from __future__ import annotations

import numpy as np

from robotnav.planning import _kernels as K
from robotnav.planning.prepared import PlanningGrid

MAX_MERGED_TURN_RAD = np.radians(135.0)  # a merged corner turns less than this


def drop_duplicates(pts: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """Remove consecutive points closer than ``eps``."""
    pts = np.asarray(pts, dtype=float)
    if len(pts) < 2:
        return pts
    keep = np.ones(len(pts), dtype=bool)
    keep[1:] = np.hypot(*np.diff(pts, axis=0).T) > eps
    return pts[keep]


def drop_collinear(pts: np.ndarray, tol_rad: float = 1e-6) -> np.ndarray:
    """Keep the end points and every point where the direction changes by more than ``tol_rad``."""
    pts = drop_duplicates(pts)
    if len(pts) < 3:
        return pts
    d = np.diff(pts, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs(np.angle(np.exp(1j * (h[1:] - h[:-1]))))
    keep = np.ones(len(pts), dtype=bool)
    keep[1:-1] = turn > tol_rad
    return pts[keep]


def line_of_sight_key_points(pts_cells: np.ndarray, pg: PlanningGrid,
                             merge_gap_m: float = 0.0) -> np.ndarray:
    """Key points (cell coordinates in and out): the real turning points of the path.

    1. collinear points dropped; 2. greedy line-of-sight shortcuts on the inflated map;
    3. with ``merge_gap_m`` > 0, neighbouring key points that turn the same way (the several
    vertices a shortcut path needs around a rounded inflated corner) merged into one corner where
    the two new segments are free. Consecutive input points must be connected by free segments;
    every new segment is checked along its whole length.
    """
    pts = drop_collinear(pts_cells)
    if len(pts) < 3:
        return pts
    px = np.ascontiguousarray(pts[:, 0])
    py = np.ascontiguousarray(pts[:, 1])
    idx = K.string_pull(px, py, pg.padded, pg.thr_c, pg.delta_c)
    pts = drop_collinear(pts[idx])
    if merge_gap_m > 0 and len(pts) >= 4:
        mx, my = K.merge_corners(np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]),
                                 pg.padded, pg.thr_c, pg.delta_c, merge_gap_m / pg.resolution,
                                 MAX_MERGED_TURN_RAD)
        pts = drop_collinear(np.stack([mx, my], axis=-1))
    return pts
