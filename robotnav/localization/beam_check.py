"""Negative evidence for a pose on a map: does each lidar beam stop where the map says it should?

An endpoint lying near *some* wall is weak evidence in a dense map: a wrong pose's endpoints in a
maze still fall near walls, and a pose shifted along a thin wall keeps its points inside it.
The beam itself says more: from the sensor at the pose, walk the map's cells along the beam
(an exact cell traversal, Amanatides-Woo) up to the measured range plus a tolerance. The beam is

- **consistent** (0) when it first enters an occupied cell within ``tol`` of the measured range;
- **through** (1) when it enters an occupied cell short of ``range - tol``: the beam passed where
  the map has a wall;
- **short** (2) when no occupied cell lies within ``range + tol``: the map says free space where
  the scan saw a return (an unmapped object, or the wrong place);
- **unverifiable** (3) when it enters an unknown cell, or leaves the map, before deciding.

``tol = tol_m + tol_rel * range`` covers the range noise (a few sigma of a relative noise) and a
small pose error. The walk is one compiled pass over the beams (numba, ``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.compiled import kernel
from robotnav.core.types import Pose2D
from robotnav.maps.grid import OccupancyGrid

CONSISTENT, THROUGH, SHORT, UNVERIFIABLE = 0, 1, 2, 3
_FREE, _OCC, _UNK = 0, 1, 2


@kernel
def _check(cells, w, h, inv_res, ox, oy, ang, rng, tol_m, tol_rel, out):
    """Classify beams from grid-frame origin ``(ox, oy)`` (metres from the grid's lower-left
    corner) along grid-frame angles ``ang`` with measured ranges ``rng`` (metres)."""
    px = ox * inv_res
    py = oy * inv_res
    for i in range(ang.size):
        dx = math.cos(ang[i])
        dy = math.sin(ang[i])
        tol = tol_m + tol_rel * rng[i]
        lo = (rng[i] - tol) * inv_res            # cells along the beam
        hi = (rng[i] + tol) * inv_res
        ix = int(math.floor(px))
        iy = int(math.floor(py))
        if ix < 0 or iy < 0 or ix >= w or iy >= h:
            out[i] = UNVERIFIABLE
            continue
        c = cells[iy * w + ix]
        if c == _OCC:
            out[i] = THROUGH if lo > 0.0 else CONSISTENT
            continue
        if c == _UNK:
            out[i] = UNVERIFIABLE
            continue
        sx = 1 if dx > 0.0 else -1
        sy = 1 if dy > 0.0 else -1
        tdx = abs(1.0 / dx) if dx != 0.0 else math.inf
        tdy = abs(1.0 / dy) if dy != 0.0 else math.inf
        tx = ((ix + 1 - px) if dx > 0.0 else (px - ix)) * tdx if dx != 0.0 else math.inf
        ty = ((iy + 1 - py) if dy > 0.0 else (py - iy)) * tdy if dy != 0.0 else math.inf
        res = SHORT
        while True:
            if tx < ty:
                t = tx
                tx += tdx
                ix += sx
            else:
                t = ty
                ty += tdy
                iy += sy
            if t > hi:
                res = SHORT
                break
            if ix < 0 or iy < 0 or ix >= w or iy >= h:
                res = UNVERIFIABLE
                break
            c = cells[iy * w + ix]
            if c == _OCC:
                res = THROUGH if t < lo else CONSISTENT
                break
            if c == _UNK:
                res = UNVERIFIABLE
                break
        out[i] = res


class BeamCheck:
    """Beams of a scan checked against a map from hypothesised poses (build once per map)."""

    def __init__(self, grid: OccupancyGrid, tol_m: float, tol_rel: float) -> None:
        cells = np.zeros(grid.shape, dtype=np.int8)
        cells[grid.unknown] = _UNK
        cells[grid.occupied] = _OCC
        self._cells = np.ascontiguousarray(cells).ravel()
        self._h, self._w = grid.shape
        self._inv_res = 1.0 / grid.resolution
        self._origin_inv = grid.origin.inverse()
        self.tol_m = float(tol_m)
        self.tol_rel = float(tol_rel)
        warm_up()

    def classify(self, ranges: np.ndarray, angles: np.ndarray, sensor: Pose2D) -> np.ndarray:
        """Per beam (int8): CONSISTENT, THROUGH, SHORT or UNVERIFIABLE, for beams of ``ranges``
        (m) along ``angles`` (rad, the sensor frame) from a sensor at ``sensor`` (map frame)."""
        local = self._origin_inv.compose(sensor)
        ranges = np.ascontiguousarray(ranges, dtype=np.float64)
        ang = np.ascontiguousarray(np.asarray(angles, dtype=np.float64) + local.yaw)
        out = np.empty(ranges.size, dtype=np.int8)
        _check(self._cells, self._w, self._h, self._inv_res, local.x, local.y, ang, ranges,
               self.tol_m, self.tol_rel, out)
        return out

    def contradicted(self, ranges: np.ndarray, angles: np.ndarray, sensor: Pose2D) -> tuple[int, int]:
        """(beams that contradict the map, beams that could be checked)."""
        codes = self.classify(ranges, angles, sensor)
        checked = int(np.count_nonzero(codes != UNVERIFIABLE))
        bad = int(np.count_nonzero((codes == THROUGH) | (codes == SHORT)))
        return bad, checked


def warm_up() -> None:
    """Load (or compile once per machine) the beam walk before the first scan needs it."""
    cells = np.zeros(9, dtype=np.int8)
    cells[2] = _OCC
    one = np.ones(1)
    _check(cells, 3, 3, 1.0, 0.5, 0.5, one * 0.0, one, 0.1, 0.01, np.empty(1, dtype=np.int8))
