"""The paper's improved A* (section III-B, C): adaptive step, key points, cubic Bézier smoothing.

1. Search with the adaptive step of eqs. 3-4 (:func:`robotnav.planning._kernels.adaptive_astar`),
   any-angle: the search's nodes are points (the first is the start point itself), and from each
   node it tries ``headings`` evenly spaced headings plus the heading straight at the goal. On
   every heading, x1 and x2 are the static obstacles in the near and far zones ahead, counted in
   squares of the minimum step (blocked area / l_min^2); d is 1 when a dynamic obstacle lies in
   that heading's sector within the far zone; then eqs. 3-4: l = f * l_max when d = 0, and
   l = f * l_min = l_min when d = 1 (f = 1), within [l_min, l_max]. The step goes exactly l along
   the heading (no lattice) when its whole segment is free on the inflated map (checked
   continuously: a long step never jumps a thin wall); if not, the step of l_min on that heading
   is tried; if that is blocked too, the heading has no successor. So every step of the search
   is within [l_min, l_max], except the last one onto the goal point (a node within l_max of the
   goal links to it), which can be shorter. Nodes are told apart by the square (of side
   l_min / sqrt(2), at least one cell: memory stays one node per cell) they land in.

   A passage narrower than l_min: the step is never cut below l_min to squeeze through, and steps
   along a passage are not limited by its width. A passage is entered only by a step whose whole
   segment lies in its free band (the points where the clearance exceeds the inflation radius):
   a band one cell wide is threaded by l_min steps along it once a node lands in line with it,
   but a band narrower than a cell, or one no heading lines up with, may be missed. When the
   adaptive search then finds no path at all, the plan falls back to the unit-step grid A*
   (``PlanResult.fallback``; ``fallback_used`` in ``robotnav plan --json``), whose steps are one
   cell, below l_min: the planner stays complete, and the fallback is reported, never silent.
2. Key points: collinear nodes removed, greedy line-of-sight shortcuts on the inflated map, and
   neighbouring key points that turn the same way merged into one corner where that stays free.
3. Cubic Bézier smoothing between key points (:mod:`robotnav.planning.smoothing`), every sample
   checked; colliding curves are tightened or their corner kept.
"""

from __future__ import annotations

import math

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
        xs, ys, expanded = K.adaptive_astar(
            pg.integral, pg.padded, float(s_f[0]), float(s_f[1]), float(g_f[0]), float(g_f[1]),
            p.l_min_m / res, p.l_max_m / res, p.k1, p.k2, p.c, p.near_zone_m / res,
            p.far_zone_m / res, (p.l_min_m / res) ** 2, np.ascontiguousarray(dyn_c, dtype=float),
            int(p.headings), pg.thr_c, pg.delta_c, max(p.l_min_m / res / math.sqrt(2.0), 1.0))
        expanded = int(expanded)
        fallback = False
        if xs.size:
            raw = np.stack([xs, ys], axis=-1)  # the search's points, start point to goal point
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
