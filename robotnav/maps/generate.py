"""Map builders: rectangles, thick segments, seeded random clutter and seeded mazes.

Everything here is vectorised over cells (boolean masks from coordinate comparisons); the maze's
spanning tree is a loop over maze cells (tens of them), never over grid cells.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from robotnav.core.types import Pose2D
from robotnav.maps.grid import OccupancyGrid


class Canvas:
    """A blank occupancy array with world-coordinate drawing helpers (origin = lower-left corner)."""

    def __init__(self, width_m: float, height_m: float, resolution: float,
                 origin_xy: tuple[float, float] = (0.0, 0.0)) -> None:
        self.resolution = float(resolution)
        self.origin = Pose2D(origin_xy[0], origin_xy[1], 0.0)
        nx = int(round(width_m / resolution))
        ny = int(round(height_m / resolution))
        self.occupied = np.zeros((ny, nx), dtype=bool)
        ix = np.arange(nx)
        iy = np.arange(ny)
        # cell centres in the map frame
        self._cx = self.origin.x + (ix + 0.5) * resolution
        self._cy = self.origin.y + (iy + 0.5) * resolution

    def rect(self, x0: float, y0: float, x1: float, y1: float) -> Canvas:
        """Fill the cells whose centres lie in [x0, x1] x [y0, y1]."""
        xs = (self._cx >= min(x0, x1)) & (self._cx <= max(x0, x1))
        ys = (self._cy >= min(y0, y1)) & (self._cy <= max(y0, y1))
        self.occupied |= ys[:, None] & xs[None, :]
        return self

    def box(self, cx: float, cy: float, size_x: float, size_y: float) -> Canvas:
        """A rectangle given by its centre and size."""
        return self.rect(cx - size_x / 2, cy - size_y / 2, cx + size_x / 2, cy + size_y / 2)

    def segment(self, x0: float, y0: float, x1: float, y1: float, thickness_m: float) -> Canvas:
        """A thick line segment (a capsule): cells within thickness/2 of the segment."""
        px = self._cx[None, :] - x0
        py = self._cy[:, None] - y0
        dx, dy = x1 - x0, y1 - y0
        ll = dx * dx + dy * dy
        t = np.clip((px * dx + py * dy) / ll, 0.0, 1.0) if ll > 0 else np.zeros_like(px + py)
        self.occupied |= np.hypot(px - t * dx, py - t * dy) <= thickness_m / 2
        return self

    def border(self, thickness_m: float) -> Canvas:
        """Walls along the four edges of the map."""
        n = max(1, int(round(thickness_m / self.resolution)))
        self.occupied[:n, :] = True
        self.occupied[-n:, :] = True
        self.occupied[:, :n] = True
        self.occupied[:, -n:] = True
        return self

    def clear_disc(self, x: float, y: float, radius_m: float) -> Canvas:
        """Free the cells within ``radius_m`` of (x, y)."""
        d = np.hypot(self._cx[None, :] - x, self._cy[:, None] - y)
        self.occupied &= ~(d <= radius_m)
        return self

    def grid(self, name: str = "") -> OccupancyGrid:
        return OccupancyGrid(self.occupied.copy(), self.resolution, self.origin, name=name)


def random_rectangles(seed: int, *, width_m: float = 8.0, height_m: float = 10.0,
                      resolution: float = 0.05, n_rects: int = 25,
                      size_range_m: tuple[float, float] = (0.2, 1.5),
                      wall_thickness_m: float = 0.1,
                      keep_free: Sequence[tuple[float, float, float]] = ()) -> OccupancyGrid:
    """A cluttered map: outer walls and ``n_rects`` axis-aligned rectangles, placed by ``seed``.

    ``keep_free`` is a list of discs (x, y, radius_m) cleared after drawing (e.g. start and goal).
    The same seed always gives the same map.
    """
    rng = np.random.default_rng(seed)
    c = Canvas(width_m, height_m, resolution).border(wall_thickness_m)
    lo, hi = size_range_m
    sizes = rng.uniform(lo, hi, size=(n_rects, 2))
    thin = rng.random(n_rects) < 0.5  # half of them are wall-like: one side thin
    sizes[thin, rng.integers(0, 2, size=int(thin.sum()))] = lo
    centres = rng.uniform([0.0, 0.0], [width_m, height_m], size=(n_rects, 2))
    for (cx, cy), (sx, sy) in zip(centres, sizes, strict=True):
        c.box(float(cx), float(cy), float(sx), float(sy))
    for x, y, r in keep_free:
        c.clear_disc(x, y, r)
    return c.grid(name=f"random_rectangles_{seed}")


def maze(seed: int, *, cells_x: int = 8, cells_y: int = 8, cell_m: float = 1.25,
         resolution: float = 0.05, wall_thickness_m: float = 0.1) -> OccupancyGrid:
    """A perfect maze (one route between any two maze cells) on a ``cells_x`` x ``cells_y`` lattice.

    Maze cell (i, j) is the square ``[i, i+1] x [j, j+1] * cell_m``; corridors are
    ``cell_m - wall_thickness_m`` wide. The spanning tree is a seeded depth-first search.
    """
    rng = np.random.default_rng(seed)
    # walls between maze cells: east[i, j] is the wall east of (i, j); north[i, j] north of it
    east = np.ones((cells_x, cells_y), dtype=bool)
    north = np.ones((cells_x, cells_y), dtype=bool)
    seen = np.zeros((cells_x, cells_y), dtype=bool)
    stack = [(0, 0)]
    seen[0, 0] = True
    while stack:
        i, j = stack[-1]
        options = [(di, dj) for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))
                   if 0 <= i + di < cells_x and 0 <= j + dj < cells_y and not seen[i + di, j + dj]]
        if not options:
            stack.pop()
            continue
        di, dj = options[int(rng.integers(len(options)))]
        if di == 1:
            east[i, j] = False
        elif di == -1:
            east[i - 1, j] = False
        elif dj == 1:
            north[i, j] = False
        else:
            north[i, j - 1] = False
        seen[i + di, j + dj] = True
        stack.append((i + di, j + dj))
    w, h = cells_x * cell_m, cells_y * cell_m
    c = Canvas(w, h, resolution).border(wall_thickness_m)
    t = wall_thickness_m
    for i in range(cells_x):
        for j in range(cells_y):
            x1, y0, y1 = (i + 1) * cell_m, j * cell_m, (j + 1) * cell_m
            if east[i, j] and i < cells_x - 1:
                c.rect(x1 - t / 2, y0 - t / 2, x1 + t / 2, y1 + t / 2)
            xn0, xn1, yn = i * cell_m, (i + 1) * cell_m, (j + 1) * cell_m
            if north[i, j] and j < cells_y - 1:
                c.rect(xn0 - t / 2, yn - t / 2, xn1 + t / 2, yn + t / 2)
    return c.grid(name=f"maze_{seed}")


def random_free_pair(grid: OccupancyGrid, clearance_m: float, rng: np.random.Generator,
                     min_separation_m: float = 0.0, tries: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """Two random points whose clearance exceeds ``clearance_m``, at least ``min_separation_m`` apart.

    Raises ValueError when the map has no such pair within ``tries`` draws.
    """
    free_iy, free_ix = np.nonzero(grid.distance.values > clearance_m)
    if free_ix.size == 0:
        raise ValueError("the map has no cell with that clearance")
    for _ in range(tries):
        k = rng.integers(free_ix.size, size=2)
        a = grid.cell_to_world(free_ix[k[0]], free_iy[k[0]])
        b = grid.cell_to_world(free_ix[k[1]], free_iy[k[1]])
        if math.hypot(*(b - a)) >= min_separation_m:
            return a, b
    raise ValueError(f"no pair of free points {min_separation_m} m apart in {tries} draws")
