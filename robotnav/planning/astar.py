"""Traditional A* (paper section III-A): 8- or 4-neighbourhood, Euclidean heuristic (eq. 2).

Optimal on the grid graph whose nodes are the free cells (centre clearance > inflation radius)
and whose edges are the unit and diagonal moves (a diagonal needs both cells beside it free).
The path is the raw cell polyline; its key points are the cells where the direction changes.
"""

from __future__ import annotations

import numpy as np

from robotnav.planning.base import GridPlanner, SearchOutcome, grid_search
from robotnav.planning.keypoints import drop_collinear, drop_duplicates


class AStarPlanner(GridPlanner):
    name = "astar"

    def _search(self, start, goal, s_cell, g_cell, dyn) -> SearchOutcome | None:
        pg = self.pg
        nodes, expanded = grid_search(pg, s_cell, g_cell, self.params.connectivity)
        if nodes is None:
            return None
        raw = drop_duplicates(np.vstack([pg.to_cells(start), pg.centres(nodes), pg.to_cells(goal)]))
        return SearchOutcome(raw_cells=raw, key_cells=drop_collinear(raw), path_cells=raw,
                             expanded=expanded, smoothed=False, kept_corners=0, fallback=False)
