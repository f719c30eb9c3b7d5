"""Traditional A*: optimal on the grid (against scipy's Dijkstra), typed failures."""

import math

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from robotnav.core.errors import GoalOccupied, NoPath, OutsideMap, StartOccupied
from robotnav.maps.generate import random_rectangles
from robotnav.maps.grid import OccupancyGrid
from robotnav.planning import make_planner
from robotnav.planning.metrics import densify
from robotnav.planning.params import PlannerParams
from robotnav.planning.prepared import PlanningGrid

R = 0.15


def grid_graph(free: np.ndarray, connectivity: int):
    """The grid graph, built independently: free cells; diagonals need both side cells free."""
    ny, nx = free.shape
    idx = np.arange(nx * ny).reshape(ny, nx)
    rows, cols, w = [], [], []
    moves = [(1, 0), (0, 1)] + ([(1, 1), (1, -1)] if connectivity == 8 else [])
    for dx, dy in moves:
        ys = slice(max(0, -dy), ny - max(0, dy))
        xs = slice(0, nx - dx)
        a = free[ys, xs]
        b = free[max(0, dy): ny - max(0, -dy) or None, dx:]
        ok = a & b
        if dx and dy:
            ok &= free[ys, dx:] & free[max(0, dy): ny - max(0, -dy) or None, xs]
        src = idx[ys, xs][ok]
        dst = idx[max(0, dy): ny - max(0, -dy) or None, dx:][ok]
        rows += [src, dst]
        cols += [dst, src]
        w += [np.full(src.size, math.hypot(dx, dy))] * 2
    rows, cols, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
    return coo_matrix((w, (rows, cols)), shape=(nx * ny, nx * ny)).tocsr()


@pytest.mark.parametrize("connectivity", [8, 4])
def test_astar_cost_equals_dijkstra_on_random_maps(connectivity):
    params = PlannerParams(connectivity=connectivity)
    checked = 0
    for seed in range(12):
        grid = random_rectangles(seed, width_m=4.0, height_m=3.0, n_rects=12, size_range_m=(0.1, 1.0))
        pg = PlanningGrid(grid, R)
        free = pg.free.astype(bool)
        ny, nx = free.shape
        graph = grid_graph(free, connectivity)
        rng = np.random.default_rng(seed)
        # end points clearly free (not at the inflation boundary, where a round trip through
        # metres could tip the test either way); the graph has every free cell
        cells = np.flatnonzero((pg.padded[1:-1, 1:-1] > pg.radius_c + 0.1).ravel())
        src = int(rng.choice(cells))
        dist = dijkstra(graph, indices=src)
        planner = make_planner("astar", pg, params, R)
        start = pg.to_world(np.array([src % nx + 0.5, src // nx + 0.5]))
        for dst in rng.choice(cells, size=6, replace=False):
            goal = pg.to_world(np.array([dst % nx + 0.5, dst // nx + 0.5]))
            if not np.isfinite(dist[dst]):
                with pytest.raises(NoPath):
                    planner.plan(start, goal)
                continue
            r = planner.plan(start, goal)
            assert r.metrics.length_m == pytest.approx(dist[dst] * grid.resolution, rel=1e-9, abs=1e-9)
            checked += 1
    assert checked > 40


def test_astar_path_is_collision_free_and_ends_exactly():
    grid = random_rectangles(5, width_m=6, height_m=6, n_rects=15, keep_free=[(0.8, 0.8, 0.5), (5.2, 5.2, 0.5)])
    r = make_planner("astar", grid, None, R).plan((0.8, 0.8), (5.2, 5.2))
    pts = r.path.points
    assert np.allclose(pts[0], (0.8, 0.8)) and np.allclose(pts[-1], (5.2, 5.2))
    assert grid.distance.distance_at(densify(pts, 0.005)).min() > R
    assert r.metrics.min_clearance_m > R
    assert r.metrics.path_nodes == len(r.raw_points) and r.expanded_nodes > 0


def _two_rooms():
    occ = np.zeros((40, 60), dtype=bool)  # 3 m x 2 m
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 30] = True  # a full wall: two rooms
    return OccupancyGrid(occ, 0.05)


@pytest.mark.parametrize("name", ["astar", "improved"])
def test_typed_failures(name):
    planner = make_planner(name, _two_rooms(), None, 0.2)
    with pytest.raises(OutsideMap, match=r"start \(-1, 1\) is outside the map"):
        planner.plan((-1.0, 1.0), (1.0, 1.0))
    with pytest.raises(OutsideMap, match="goal"):
        planner.plan((0.5, 1.0), (1.0, float("nan")))
    with pytest.raises(StartOccupied, match="inflated obstacle"):
        planner.plan((1.52, 1.0), (0.5, 1.0))  # beside the wall
    with pytest.raises(GoalOccupied, match="inflated obstacle"):
        planner.plan((0.5, 1.0), (0.1, 1.0))  # beside the outer wall
    with pytest.raises(NoPath, match=r"no path from \(0.5, 1\) to \(2.5, 1\)"):
        planner.plan((0.5, 1.0), (2.5, 1.0))
    assert NoPath.exit_status == 1 and StartOccupied.exit_status == 2 and OutsideMap.exit_status == 2
