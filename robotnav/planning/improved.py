"""The paper's improved A* (section III-B, C): adaptive step, key points, cubic Bézier smoothing.

1. Search with the adaptive step of eqs. 3-4 (:func:`robotnav.planning._kernels.adaptive_astar`):
   per node and direction, x1 and x2 are the static obstacles in the near and far zones, counted
   in squares of the minimum step (blocked area / l_min^2); d is 1 when a dynamic obstacle lies in
   that direction within the far zone; f and l follow eqs. 3-4, and l is taken in whole units of
   a node lattice of spacing l_min (so l_min = 0.1, l_max = 0.2 m give steps of 0.1 or 0.2 m along
   the axes and 0.14 m diagonally). Each step is checked cell by cell along its whole segment
   against the inflated map (a long step never jumps a thin wall). In a band along the inflated
   boundary the search also takes one-cell steps: near obstacles the steps are shorter and the
   search can thread passages narrower than the lattice. Should the search still miss a passage,
   the plan falls back to the unit-step grid search (``PlanResult.fallback``): the planner is
   complete.
2. Key points: collinear nodes removed, greedy line-of-sight shortcuts on the inflated map, and
   neighbouring key points that turn the same way merged into one corner where that stays free.
3. Cubic Bézier smoothing between key points (:mod:`robotnav.planning.smoothing`), every sample
   checked; colliding curves are tightened or their corner kept.
"""

from __future__ import annotations

import numpy as np

from robotnav.planning import _kernels as K
from robotnav.planning.base import GridPlanner, SearchOutcome, grid_search
from robotnav.planning.keypoints import drop_duplicates, line_of_sight_key_points
from robotnav.planning.params import PlannerParams
from robotnav.planning.smoothing import densify, smooth


def step_length_m(x1: float, x2: float, d: int, params: PlannerParams) -> float:
    """The adaptive step of eqs. 3-4 for obstacle counts x1 (near), x2 (far) and d (dynamic)."""
    p = params
    return float(K.step_length(float(x1), float(x2), int(d), p.l_min_m, p.l_max_m, p.k1, p.k2, p.c))


def lattice_cells(params: PlannerParams, resolution: float) -> int:
    """Spacing (cells) of the improved search's node lattice: l_min in whole cells, at least 1."""
    return max(1, int(round(params.l_min_m / resolution)))


class ImprovedAStarPlanner(GridPlanner):
    name = "improved"

    def __init__(self, grid, params: PlannerParams, inflation_radius_m: float,
                 smooth: bool | None = None) -> None:
        super().__init__(grid, params, inflation_radius_m)
        self.smooth = params.smooth if smooth is None else bool(smooth)

    def _search(self, start, goal, s_cell, g_cell, dyn) -> SearchOutcome | None:
        pg, p = self.pg, self.params
        res = pg.resolution
        s_f, g_f = pg.to_cells(start), pg.to_cells(goal)
        dyn_c = np.zeros((0, 3))
        if len(dyn):
            dyn_c = np.column_stack([pg.to_cells(dyn[:, :2]), dyn[:, 2] / res])
        l_max_c = p.l_max_m / res
        lattice = lattice_cells(p, res)
        nodes, expanded = K.adaptive_astar(
            pg.free, pg.integral, pg.padded, int(s_cell[0]), int(s_cell[1]), float(g_f[0]), float(g_f[1]),
            res, lattice, p.l_min_m, p.l_max_m, p.k1, p.k2, p.c, p.near_zone_m / res, p.far_zone_m / res,
            (p.l_min_m / res) ** 2, np.ascontiguousarray(dyn_c, dtype=float), int(p.connectivity),
            pg.thr_c, pg.delta_c, 1.5 * l_max_c + 1.5, pg.radius_c + lattice / 2 + 0.5)
        expanded = int(expanded)
        fallback = False
        if nodes.size:
            raw = np.vstack([s_f, pg.centres(nodes[:-1]), g_f])  # the last node is the goal point
        else:
            nodes, more = grid_search(pg, s_cell, g_cell, p.connectivity)
            expanded += more
            if nodes is None:
                return None
            fallback = True
            raw = np.vstack([s_f, pg.centres(nodes), g_f])
        raw = drop_duplicates(raw)
        key = line_of_sight_key_points(raw, pg, p.corner_merge_m)
        if self.smooth:
            path, kept = smooth(key, pg, p.handle_ratio, p.max_cut_m, p.path_spacing_m)
        else:
            path, kept = densify(key, p.path_spacing_m / res), 0
        return SearchOutcome(raw_cells=raw, key_cells=key, path_cells=path, expanded=expanded,
                             smoothed=self.smooth, kept_corners=kept, fallback=fallback)
