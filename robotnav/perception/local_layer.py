"""The local obstacle layer: a rolling log-odds grid around the robot.

The layer is an ``n x n`` window of a lattice aligned with the static map's frame (its origin and
axes, spacing ``local_resolution_m``), re-centred on the robot before each update; cells that
scroll out are forgotten. Each scan:

* beam endpoints add ``hit_log_odds`` to their cell (one hit per cell per scan);
* free space is carved along every valid beam. Free is the default state (the layer only holds
  evidence of obstacles, log-odds in [0, ``max_log_odds``]), so only cells holding evidence need
  the test: each is given the beam nearest to it in bearing (seen from the laser), and if it lies
  closer than that beam's range minus ``clear_margin_m`` it loses ``miss_log_odds``. Cells in a
  bearing gap wider than ``max_beam_gap_deg`` (behind invalid beams) are left alone. This is ray
  tracing done per cell instead of per beam sample: vectorised over cells, no loop over beams;
* everything decays toward free with time constant ``unseen_decay_s``.

A cell is an obstacle while its log-odds exceed ``occupied_log_odds``: one hit makes an obstacle,
and a cell seen free again is cleared after ``ceil((max - occupied) / miss)`` scans (3 scans =
0.3 s at 10 Hz with the defaults).
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.types import Pose2D
from robotnav.maps.grid import OccupancyGrid
from robotnav.perception import _costmap_kernels
from robotnav.perception import _scan_kernels as _kernels
from robotnav.perception.params import PerceptionParams


class LocalLayer:
    """Rolling obstacle layer; points are given in the map frame."""

    def __init__(self, params: PerceptionParams, frame: Pose2D | None = None) -> None:
        self.params = params
        self.resolution = float(params.local_resolution_m)
        self.n = max(4, int(round(params.local_size_m / self.resolution)))
        frame = Pose2D() if frame is None else frame
        self.frame = frame  # the static map's origin: the layer's lattice is aligned with it
        self._from_map = frame.inverse()
        self.log_odds = np.zeros((self.n, self.n))
        self.g0 = np.array([0, 0], dtype=np.intp)  # lattice index of cell [0, 0] (x, y)
        self._centred = False
        self._stamp: float | None = None
        self._occ = np.zeros((self.n, self.n), dtype=bool)
        self.version = 0  # bumped whenever the set of obstacle cells (or its placement) changes

    # geometry --------------------------------------------------------------------------------
    def to_grid(self, xy_map: np.ndarray) -> np.ndarray:
        """Map-frame points into the layer's (static map's) frame."""
        if self.frame.x == 0.0 and self.frame.y == 0.0 and self.frame.yaw == 0.0:
            return np.asarray(xy_map, dtype=float)
        return self._from_map.transform_points(np.atleast_2d(xy_map))

    @property
    def corner(self) -> np.ndarray:
        """The window's lower-left corner in the layer's frame."""
        return self.g0 * self.resolution

    def recenter(self, xy_grid: np.ndarray) -> None:
        """Scroll the window so that ``xy_grid`` (layer frame) lies in its central cell."""
        g0 = np.floor(np.asarray(xy_grid, dtype=float) / self.resolution).astype(np.intp) - self.n // 2
        if not self._centred:
            self.g0, self._centred = g0, True
            return
        d = g0 - self.g0
        if not d.any():
            return
        dx, dy = int(d[0]), int(d[1])
        n = self.n
        new = np.zeros_like(self.log_odds)
        if abs(dx) < n and abs(dy) < n:
            new[max(0, -dy):n - max(0, dy), max(0, -dx):n - max(0, dx)] = \
                self.log_odds[max(0, dy):n - max(0, -dy), max(0, dx):n - max(0, -dx)]
        self.log_odds = new
        self.g0 = g0
        if self._occ.any():
            self.version += 1
        self._occ = self.log_odds > self.params.occupied_log_odds

    # update ----------------------------------------------------------------------------------
    def update(self, t: float, points_map: np.ndarray, mark: np.ndarray, sensor_map: np.ndarray,
               angle_increment: float) -> None:
        """Integrate one scan: ``points_map`` are all valid endpoints (they clear along their beam),
        ``mark`` selects those that mark their cell; ``sensor_map`` is the laser position."""
        p = self.params
        pts = self.to_grid(points_map)
        sensor = self.to_grid(np.asarray(sensor_map, dtype=float).reshape(1, 2))[0]
        self.recenter(sensor)
        decay = 1.0
        if p.unseen_decay_s > 0 and self._stamp is not None and t > self._stamp:
            decay = math.exp(-(t - self._stamp) / p.unseen_decay_s)
        self._stamp = t
        rel = pts - sensor
        ba = np.arctan2(rel[:, 1], rel[:, 0])
        br = np.hypot(rel[:, 0], rel[:, 1])
        max_gap = max(math.radians(p.max_beam_gap_deg), 0.75 * angle_increment)
        occ, changed = _kernels.layer_update(
            self.log_odds.reshape(-1), self._occ.reshape(-1), self.n, self.resolution, int(self.g0[0]),
            int(self.g0[1]), decay, np.ascontiguousarray(pts, dtype=float),
            np.ascontiguousarray(mark, dtype=bool), float(sensor[0]), float(sensor[1]), ba, br,
            np.argsort(ba, kind="stable"), max_gap, p.clear_margin_m, p.hit_log_odds, p.miss_log_odds, p.max_log_odds,
            p.occupied_log_odds)
        if changed:
            self.version += 1
        self._occ = occ.reshape(self.n, self.n)

    # queries ---------------------------------------------------------------------------------
    def occupied(self) -> np.ndarray:
        """Obstacle cells of the window, ``[iy, ix]`` (read-only view)."""
        v = self._occ.view()
        v.setflags(write=False)
        return v

    def occupied_points(self) -> np.ndarray:
        """Centres (map frame) of the obstacle cells."""
        iy, ix = np.nonzero(self._occ)
        pts = np.stack([(ix + self.g0[0] + 0.5) * self.resolution,
                        (iy + self.g0[1] + 0.5) * self.resolution], axis=-1)
        return self.frame.transform_points(pts) if pts.size else pts.reshape(0, 2)

    def clear(self) -> None:
        """Forget every mark (recovery behaviour)."""
        if self._occ.any():
            self.version += 1
        self.log_odds[:] = 0.0
        self._occ = np.zeros_like(self._occ)

    def cover_window(self, grid: OccupancyGrid) -> tuple[int, int, int, int]:
        """Rows ``r0:r1`` and columns ``c0:c1`` of ``grid`` outside which :meth:`overlay` is
        ``False`` (the window's footprint on the grid; empty, ``r1 <= r0``, when the layer holds
        no obstacle)."""
        if not self._occ.any():
            return 0, 0, 0, 0
        x0, y0 = self.corner
        ny, nx = grid.shape
        return _costmap_kernels.cover_window(self.n, self.resolution, float(grid.resolution), float(x0),
                                             float(y0), ny, nx)

    def overlay(self, grid: OccupancyGrid) -> np.ndarray:
        """``grid``-shaped mask of the grid's cells covered by an obstacle cell of the layer.

        ``grid`` must share the layer's frame (the static map). A grid cell is covered if any of
        its ``k x k`` sub-samples (``k = ceil(grid res / layer res)``) falls in an obstacle cell.
        """
        if not self._occ.any():
            return np.zeros(grid.shape, dtype=bool)
        x0, y0 = self.corner
        ny, nx = grid.shape
        return _costmap_kernels.overlay(self._occ, int(self.g0[0]), int(self.g0[1]), self.resolution,
                                        float(grid.resolution), float(x0), float(y0), ny, nx)
