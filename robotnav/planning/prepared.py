"""A grid prepared for planning with one inflation radius (built once per grid; a few ms).

The robot's centre may be at a point p when its *clearance* there exceeds the inflation radius.
The clearance is the grid's distance field (metres to the nearest blocked cell centre, bilinear
between cell centres, as :meth:`DistanceField.distance_at`), capped by the distance to the map's
edge (outside the map is blocked). Cell centres with clearance > radius are exactly the cells
outside ``grid.inflated(radius)``; a path whose every point has clearance > radius has
``min_clearance_m`` >= the inflation radius by construction.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.errors import GoalOccupied, OutsideMap, StartOccupied
from robotnav.maps.grid import OccupancyGrid, _to_cell_float
from robotnav.planning import _kernels as K

SAMPLE_CELLS = 0.125  # collision samples at most 1/8 cell apart


class PlanningGrid:
    """Free-cell mask, clearance (cells, padded for bilinear lookups) and an obstacle integral image."""

    def __init__(self, grid: OccupancyGrid, inflation_radius_m: float) -> None:
        if not (inflation_radius_m >= 0 and math.isfinite(inflation_radius_m)):
            raise ValueError(f"inflation radius must be a number >= 0, got {inflation_radius_m}")
        self.grid = grid
        self.resolution = res = float(grid.resolution)
        self.inflation_radius_m = float(inflation_radius_m)
        ny, nx = grid.shape
        bx = np.minimum(np.arange(nx) + 0.5, nx - np.arange(nx) - 0.5)
        by = np.minimum(np.arange(ny) + 0.5, ny - np.arange(ny) - 0.5)
        clear_c = np.minimum(grid.distance.values / res, np.minimum(by[:, None], bx[None, :]))
        self.radius_c = self.inflation_radius_m / res
        self.free = np.ascontiguousarray(clear_c > self.radius_c, dtype=np.uint8)
        self.padded = np.pad(clear_c, 1, mode="constant", constant_values=0.0)
        integral = np.zeros((ny + 1, nx + 1), dtype=np.int64)
        integral[1:, 1:] = np.cumsum(np.cumsum(grid.blocked, axis=0, dtype=np.int64), axis=1)
        self.integral = integral
        self.delta_c = SAMPLE_CELLS
        self.thr_c = self.radius_c + math.sqrt(2.0) * SAMPLE_CELLS / 2.0

    @property
    def shape(self) -> tuple[int, int]:
        return self.free.shape

    # frames ---------------------------------------------------------------------------------
    def to_cells(self, xy) -> np.ndarray:
        """Map-frame points (..., 2) to cell coordinates (cell (ix, iy) centre at ix + .5, iy + .5)."""
        fx, fy = _to_cell_float(np.asarray(xy, dtype=float), self.grid.origin, self.resolution)
        return np.stack([fx, fy], axis=-1)

    def to_world(self, fxy) -> np.ndarray:
        fxy = np.asarray(fxy, dtype=float)
        return self.grid.cell_to_world(fxy[..., 0] - 0.5, fxy[..., 1] - 0.5)

    def centres(self, nodes: np.ndarray) -> np.ndarray:
        """Cell coordinates of the centres of node indices ``iy * nx + ix``."""
        nx = self.shape[1]
        return np.stack([nodes % nx + 0.5, nodes // nx + 0.5], axis=-1).astype(float)

    # queries ----------------------------------------------------------------------------------
    def clearance_m(self, xy) -> float:
        f = self.to_cells(xy)
        return K.bilinear(self.padded, float(f[0]), float(f[1])) * self.resolution

    def segment_free(self, a_cells, b_cells) -> bool:
        return bool(K.segment_free(self.padded, float(a_cells[0]), float(a_cells[1]),
                                   float(b_cells[0]), float(b_cells[1]), self.thr_c, self.delta_c))

    def extent_text(self) -> str:
        ny, nx = self.shape
        corners = self.to_world(np.array([[0, 0], [nx, 0], [0, ny], [nx, ny]], dtype=float))
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        return f"x {lo[0]:g}..{hi[0]:g} m, y {lo[1]:g}..{hi[1]:g} m"

    def attach(self, xy, what: str) -> tuple[int, int]:
        """The cell a start or goal point joins the search at; raises the typed failures.

        ``what`` is "start" or "goal". Outside the map (or not finite): OutsideMap. Clearance at
        the point <= inflation radius, or no free cell centre reachable by a free segment:
        StartOccupied / GoalOccupied.
        """
        xy = np.asarray(xy, dtype=float).reshape(2)
        occupied = StartOccupied if what == "start" else GoalOccupied
        where = f"{what} ({xy[0]:g}, {xy[1]:g})"
        if not np.all(np.isfinite(xy)) or not bool(self.grid.contains(xy)):
            raise OutsideMap(f"{where} is outside the map ({self.extent_text()})")
        f = self.to_cells(xy)
        clear_c = K.bilinear(self.padded, float(f[0]), float(f[1]))
        clear = clear_c * self.resolution
        if not clear_c > self.radius_c:  # the same test as the free-cell mask
            raise occupied(f"{where} is inside an inflated obstacle: clearance {clear:.3f} m "
                           f"<= inflation radius {self.inflation_radius_m:.3f} m")
        ix0, iy0 = int(math.floor(f[0])), int(math.floor(f[1]))
        ny, nx = self.shape
        cands = [(ix0 + dx, iy0 + dy) for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
        # nearest centre first; on a tie (a point on a cell corner) the cell containing the point
        cands.sort(key=lambda c: (round(math.hypot(c[0] + 0.5 - f[0], c[1] + 0.5 - f[1]), 9),
                                  c != (ix0, iy0)))
        for ix, iy in cands:
            if 0 <= ix < nx and 0 <= iy < ny and self.free[iy, ix]:
                at_centre = math.hypot(ix + 0.5 - f[0], iy + 0.5 - f[1]) < 1e-9
                if at_centre or self.segment_free(f, (ix + 0.5, iy + 0.5)):
                    return ix, iy
        raise occupied(f"{where} is too close to an obstacle: clearance {clear:.3f} m leaves no "
                       f"free cell within reach (inflation radius {self.inflation_radius_m:.3f} m)")
