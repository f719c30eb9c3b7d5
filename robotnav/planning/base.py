"""What every planner shares: the result type, input checks, metrics and timing."""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Sequence

import numpy as np

from robotnav.core.errors import NoPath
from robotnav.core.types import Path
from robotnav.maps.grid import OccupancyGrid
from robotnav.planning import _kernels as K
from robotnav.planning.metrics import PathMetrics, path_metrics
from robotnav.planning.params import PlannerParams
from robotnav.planning.prepared import PlanningGrid


@dataclasses.dataclass(frozen=True, eq=False)
class PlanResult:
    """A planned path and how it was found.

    ``path.points`` is the final polyline (smoothed when smoothing is on), ``path.key_points`` the
    turning points (start and goal included), ``raw_points`` the search's nodes (start and goal
    included), all (N, 2) in metres in the map frame. ``metrics`` has the ``--json`` keys.
    """

    path: Path
    raw_points: np.ndarray
    metrics: PathMetrics
    expanded_nodes: int
    planner: str
    smoothed: bool = False
    kept_corners: int = 0
    fallback: bool = False  # improved: the adaptive search found no path; grid A* used

    @property
    def step_lengths_m(self) -> np.ndarray:
        """Lengths (m) of the search's steps, before key-point removal: ``raw_points``' legs."""
        return np.hypot(*np.diff(self.raw_points, axis=0).T) if len(self.raw_points) > 1 else np.zeros(0)


def steps_within(steps_m: np.ndarray, params: PlannerParams, tol_m: float = 1e-9) -> float:
    """Fraction of ``steps_m`` within [l_min_m, l_max_m] (1.0 for no steps)."""
    steps_m = np.asarray(steps_m, dtype=float)
    if steps_m.size == 0:
        return 1.0
    ok = (steps_m >= params.l_min_m - tol_m) & (steps_m <= params.l_max_m + tol_m)
    return float(np.count_nonzero(ok)) / steps_m.size


@dataclasses.dataclass(frozen=True, eq=False)
class SearchOutcome:
    """What a planner's ``_search`` found, in (fractional) cells: the search's nodes, the key
    points and the final polyline, each (N, 2), start and goal included."""

    raw_cells: np.ndarray
    key_cells: np.ndarray
    path_cells: np.ndarray
    expanded: int
    smoothed: bool = False
    kept_corners: int = 0
    fallback: bool = False


def parse_dynamic_obstacles(obstacles: Sequence) -> np.ndarray:
    """(M, 3) array of x, y, radius_m from items (x, y, r) or (x, y, vx, vy, r)."""
    rows = []
    for i, ob in enumerate(obstacles):
        vals = [float(v) for v in ob]
        if len(vals) == 3:
            x, y, r = vals
        elif len(vals) == 5:
            x, y, _vx, _vy, r = vals
        else:
            raise ValueError(f"dynamic obstacle {i}: expected (x, y, r) or (x, y, vx, vy, r), got {len(vals)} values")
        if not all(math.isfinite(v) for v in (x, y, r)) or r < 0:
            raise ValueError(f"dynamic obstacle {i}: expected finite x, y and radius >= 0, got {tuple(vals)}")
        rows.append((x, y, r))
    return np.array(rows, dtype=float).reshape(-1, 3)


class GridPlanner:
    """Base of the grid planners: holds the prepared grid; subclasses implement ``_search``."""

    name = ""

    def __init__(self, grid: OccupancyGrid | PlanningGrid, params: PlannerParams,
                 inflation_radius_m: float) -> None:
        self.params = params
        if isinstance(grid, PlanningGrid) and grid.inflation_radius_m == float(inflation_radius_m):
            self.pg = grid  # already prepared (several planners can share one)
        else:
            self.pg = PlanningGrid(grid.grid if isinstance(grid, PlanningGrid) else grid, inflation_radius_m)
        self.grid = self.pg.grid
        self.inflation_radius_m = float(inflation_radius_m)

    def plan(self, start_xy, goal_xy, dynamic_obstacles: Sequence = ()) -> PlanResult:
        """Plan from ``start_xy`` to ``goal_xy`` (metres, map frame).

        Raises OutsideMap, StartOccupied, GoalOccupied (exit 2) or NoPath (exit 1).
        ``dynamic_obstacles``: (x, y, r) or (x, y, vx, vy, r) items; they set d in eqs. 3-4.
        """
        t0 = time.perf_counter()
        start = np.asarray(start_xy, dtype=float).reshape(2)
        goal = np.asarray(goal_xy, dtype=float).reshape(2)
        dyn = parse_dynamic_obstacles(dynamic_obstacles)
        s_cell = self.pg.attach(start, "start")
        g_cell = self.pg.attach(goal, "goal")
        out = self._search(start, goal, s_cell, g_cell, dyn)
        if out is None:
            raise NoPath(f"no path from ({start[0]:g}, {start[1]:g}) to ({goal[0]:g}, {goal[1]:g}) "
                         f"with inflation radius {self.inflation_radius_m:.3f} m")
        elapsed_ms = (time.perf_counter() - t0) * 1e3
        return self._result(out, elapsed_ms)

    # subclasses return what they found, or None for no path
    def _search(self, start: np.ndarray, goal: np.ndarray, s_cell, g_cell,
                dyn: np.ndarray) -> SearchOutcome | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _result(self, out: SearchOutcome, elapsed_ms: float) -> PlanResult:
        pg = self.pg
        raw = pg.to_world(out.raw_cells)
        key = pg.to_world(out.key_cells)
        pts = pg.to_world(out.path_cells)
        metrics = path_metrics(pts, key, self.grid.distance,
                               turn_threshold_rad=self.params.turn_threshold_rad,
                               path_nodes=len(raw), expanded_nodes=out.expanded,
                               plan_time_ms=elapsed_ms)
        return PlanResult(path=Path(points=pts, key_points=key), raw_points=raw, metrics=metrics,
                          expanded_nodes=int(out.expanded), planner=self.name,
                          smoothed=out.smoothed, kept_corners=out.kept_corners,
                          fallback=out.fallback)


def grid_search(pg: PlanningGrid, s_cell, g_cell, connectivity: int):
    """Traditional A* between two cells: (node indices, expanded) or (None, expanded)."""
    nodes, expanded, _cost = K.grid_astar(pg.free, int(s_cell[0]), int(s_cell[1]),
                                          int(g_cell[0]), int(g_cell[1]), int(connectivity))
    return (nodes if nodes.size else None), int(expanded)
