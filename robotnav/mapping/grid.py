"""A log-odds occupancy grid updated from scans, all beams at once.

Each beam adds ``miss_logodds`` to every cell it passes through (sampled at half a cell along the
ray) and ``hit_logodds`` to the cell it ends in; a beam with no return only clears. Within one
scan a cell is updated at most once per kind: numpy's buffered ``a[idx] += v`` applies a repeated
index once, which is the usual "one observation per scan" rule, and the cells a beam ends in are
not cleared by the neighbouring beams that graze them. Values are clamped so the map can change.

Layout as :class:`robotnav.maps.grid.OccupancyGrid` (map_server): ``[iy, ix]``, row 0 at the bottom,
origin = lower-left corner of cell (0, 0), no rotation.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.types import Pose2D
from robotnav.maps.grid import OccupancyGrid


class LogOddsGrid:
    def __init__(self, shape: tuple[int, int], resolution: float, origin_xy: tuple[float, float],
                 hit: float, miss: float, clamp: float, clear_margin_m: float = 0.0,
                 clear_margin_frac: float = 0.0) -> None:
        self.shape = (int(shape[0]), int(shape[1]))
        self.resolution = float(resolution)
        self.origin_xy = (float(origin_xy[0]), float(origin_xy[1]))
        self.hit, self.miss, self.clamp = float(hit), float(miss), float(clamp)
        self.clear_margin_m, self.clear_margin_frac = float(clear_margin_m), float(clear_margin_frac)
        self.logodds = np.zeros(self.shape, dtype=np.float32)
        self.last_hit = np.full(self.shape, -1, dtype=np.int32)  # keyframe that last hit each cell

    def reset(self) -> None:
        self.logodds.fill(0.0)
        self.last_hit.fill(-1)

    def _cells(self, xy: np.ndarray) -> np.ndarray:
        """Flat indices of the cells holding points ``xy`` (N, 2); -1 outside the grid."""
        inv = 1.0 / self.resolution
        ix = np.floor((xy[:, 0] - self.origin_xy[0]) * inv).astype(np.intp)
        iy = np.floor((xy[:, 1] - self.origin_xy[1]) * inv).astype(np.intp)
        h, w = self.shape
        ok = (ix >= 0) & (iy >= 0) & (ix < w) & (iy < h)
        return np.where(ok, iy * w + ix, -1)

    def integrate(self, sensor_xy, hits_xy: np.ndarray, free_ends_xy: np.ndarray, tag: int) -> None:
        """One scan: beams from ``sensor_xy`` to ``hits_xy`` (returns) and to ``free_ends_xy``
        (no return: cleared only), all in the grid's frame."""
        sx, sy = float(sensor_xy[0]), float(sensor_xy[1])
        hits_xy = np.asarray(hits_xy, dtype=float).reshape(-1, 2)
        free_ends_xy = np.asarray(free_ends_xy, dtype=float).reshape(-1, 2)
        ends = np.concatenate([hits_xy, free_ends_xy])
        if len(ends) == 0:
            return
        step = 0.5 * self.resolution
        dx, dy = ends[:, 0] - sx, ends[:, 1] - sy
        length = np.hypot(dx, dy)
        # a return's last stretch is not cleared: its range is noisy, and a long reading grazing a
        # wall would otherwise clear the wall's surface cells along its way
        clear = length.copy()
        nh = len(hits_xy)
        clear[:nh] -= self.clear_margin_m + self.clear_margin_frac * length[:nh]
        # samples at step, 2*step, ... strictly before the end (the end cell is a hit or beyond)
        n = np.maximum(np.ceil(clear / step).astype(np.intp) - 1, 0)
        total = int(n.sum())
        flat = self.logodds.reshape(-1)
        hit_idx = self._cells(hits_xy)
        hit_idx = hit_idx[hit_idx >= 0]
        if total:
            beam = np.repeat(np.arange(len(ends)), n)
            first = np.cumsum(n) - n
            k = np.arange(total) - np.repeat(first, n) + 1          # 1 .. n per beam
            t = k * step / np.maximum(length[beam], 1e-9)
            pts = np.stack([sx + dx[beam] * t, sy + dy[beam] * t], axis=1)
            miss_idx = self._cells(pts)
            miss_idx = miss_idx[miss_idx >= 0]
            if hit_idx.size:
                is_hit = np.zeros(flat.size, dtype=bool)
                is_hit[hit_idx] = True
                miss_idx = miss_idx[~is_hit[miss_idx]]
            flat[miss_idx] += self.miss      # a repeated index is applied once (buffered)
        if hit_idx.size:
            flat[hit_idx] += self.hit
            self.last_hit.reshape(-1)[hit_idx] = tag
        np.clip(flat, -self.clamp, self.clamp, out=flat)

    # views ---------------------------------------------------------------------------------------
    def observed(self) -> np.ndarray:
        return self.logodds != 0.0

    def occupancy(self, occupied_logodds: float, free_logodds: float, *, crop_margin_cells: int | None = None,
                  name: str = "", unknown_is_occupied: bool = True) -> OccupancyGrid:
        """The trinary map: occupied above ``occupied_logodds``, free below ``free_logodds``,
        unknown between (and never observed). Cropped to the observed cells plus a margin when
        ``crop_margin_cells`` is given."""
        lo = self.logodds
        y0, y1, x0, x1 = 0, self.shape[0], 0, self.shape[1]
        if crop_margin_cells is not None:
            box = self.bbox(self.observed(), crop_margin_cells)
            if box is not None:
                y0, y1, x0, x1 = box
        sub = lo[y0:y1, x0:x1]
        occ = sub > occupied_logodds
        unknown = ~occ & (sub >= free_logodds)
        origin = Pose2D(self.origin_xy[0] + x0 * self.resolution, self.origin_xy[1] + y0 * self.resolution, 0.0)
        return OccupancyGrid(occ, self.resolution, origin, unknown=unknown,
                             unknown_is_occupied=unknown_is_occupied, name=name)

    def bbox(self, mask: np.ndarray, margin: int) -> tuple[int, int, int, int] | None:
        """(y0, y1, x0, x1) of ``mask``'s true cells grown by ``margin`` (clipped), None if empty."""
        rows = np.flatnonzero(mask.any(axis=1))
        if rows.size == 0:
            return None
        cols = np.flatnonzero(mask.any(axis=0))
        h, w = self.shape
        return (max(int(rows[0]) - margin, 0), min(int(rows[-1]) + 1 + margin, h),
                max(int(cols[0]) - margin, 0), min(int(cols[-1]) + 1 + margin, w))

    def cell_area_m2(self) -> float:
        return self.resolution * self.resolution


def grid_for(center: Pose2D, size_m: float, resolution: float) -> tuple[tuple[int, int], tuple[float, float]]:
    """(shape, origin) of a square grid of side ``size_m`` centred on ``center``, on whole cells."""
    n = max(int(math.ceil(size_m / resolution)), 1)
    ox = math.floor((center.x - 0.5 * n * resolution) / resolution) * resolution
    oy = math.floor((center.y - 0.5 * n * resolution) / resolution) * resolution
    return (n, n), (ox, oy)
