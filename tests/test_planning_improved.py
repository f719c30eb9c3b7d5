"""The improved A*: adaptive step (eqs. 3-4), key points, Bézier smoothing; never collides."""

import math

import numpy as np
import pytest

from robotnav.core.errors import NoPath
from robotnav.maps.generate import random_free_pair, random_rectangles
from robotnav.maps.grid import OccupancyGrid
from robotnav.planning import make_planner
from robotnav.planning.improved import step_length_m
from robotnav.planning.metrics import densify, heading_changes
from robotnav.planning.params import PlannerParams
from robotnav.planning.prepared import PlanningGrid
from robotnav.planning.smoothing import smooth

R = 0.2


def assert_collision_free(grid, pts, radius):
    dense = densify(pts, grid.resolution / 10)
    assert grid.contains(dense).all()
    assert grid.distance.distance_at(dense).min() > radius
    ix, iy = grid.world_to_cell(dense)
    # no sample lies in a blocked cell either
    assert not grid.blocked[iy, ix].any()


def test_step_length_follows_eqs_3_and_4():
    p = PlannerParams()  # l_min 0.1, l_max 0.2, k1 1.5, k2 0.75, c 0.5
    assert step_length_m(0, 0, 0, p) == pytest.approx(0.2)  # f = 2: clamped to l_max
    assert step_length_m(0, 1, 0, p) == pytest.approx(0.2 / 1.25)  # f = 0.8
    assert step_length_m(1, 0, 0, p) == pytest.approx(0.1)  # f = 0.5
    assert step_length_m(3, 3, 0, p) == pytest.approx(0.1)  # clamped to l_min
    assert step_length_m(0, 0, 1, p) == pytest.approx(0.1)  # a dynamic obstacle: f = 1, l = l_min


@pytest.mark.parametrize("smooth_on", [True, False])
def test_output_never_collides_on_random_maps(smooth_on):
    planned = no_path = 0
    for seed in range(40):
        grid = random_rectangles(seed, width_m=5, height_m=5, n_rects=16)
        rng = np.random.default_rng(seed)
        start, goal = random_free_pair(grid, R + 0.02, rng, min_separation_m=2.0)
        improved = make_planner("improved", grid, None, R, smooth=smooth_on)
        astar = make_planner("astar", grid, None, R)
        try:
            ref = astar.plan(start, goal)
        except NoPath:
            with pytest.raises(NoPath):
                improved.plan(start, goal)
            no_path += 1
            continue
        r = improved.plan(start, goal)  # complete: a path whenever astar finds one
        pts = r.path.points
        assert np.allclose(pts[0], start) and np.allclose(pts[-1], goal)
        assert np.allclose(r.path.key_points[0], start) and np.allclose(r.path.key_points[-1], goal)
        assert_collision_free(grid, pts, R)
        assert r.metrics.min_clearance_m > R
        assert r.smoothed == smooth_on
        # no sample farther than the output spacing from the next
        assert np.hypot(*np.diff(pts, axis=0).T).max() <= 0.05 + 1e-9
        assert r.metrics.length_m <= 1.05 * ref.metrics.length_m
        assert r.metrics.path_nodes < ref.metrics.path_nodes
        planned += 1
    assert planned >= 30


def test_dynamic_obstacle_ahead_shortens_the_steps():
    occ = np.zeros((60, 120), dtype=bool)  # 6 m x 3 m, open
    grid = OccupancyGrid(occ, 0.05)
    planner = make_planner("improved", grid, None, 0.1)
    start, goal = (0.5, 1.5), (5.5, 1.5)
    free_run = planner.plan(start, goal)
    with_dyn = planner.plan(start, goal, dynamic_obstacles=[(3.0, 1.5, 0.0, 0.0, 0.1)])
    legs = lambda r: np.hypot(*np.diff(r.raw_points, axis=0).T)  # noqa: E731
    mids = lambda r: 0.5 * (r.raw_points[1:] + r.raw_points[:-1])  # noqa: E731
    near = lambda r: (mids(r)[:, 0] > 2.5) & (mids(r)[:, 0] < 2.8)  # noqa: E731
    assert legs(free_run)[near(free_run)] == pytest.approx(0.2)  # open space: l_max
    assert legs(with_dyn)[near(with_dyn)] == pytest.approx(0.1)  # heading for it: l_min
    assert with_dyn.metrics.path_nodes > free_run.metrics.path_nodes
    # the same obstacle given as (x, y, r)
    same = planner.plan(start, goal, dynamic_obstacles=[(3.0, 1.5, 0.1)])
    assert np.array_equal(same.raw_points, with_dyn.raw_points)
    with pytest.raises(ValueError, match="dynamic obstacle 0"):
        planner.plan(start, goal, dynamic_obstacles=[(1.0, 2.0)])


def test_static_obstacles_shorten_the_steps():
    occ = np.zeros((60, 120), dtype=bool)
    occ[:, 70:72] = True  # a wall at x = 3.5 .. 3.6 with a 0.1 m gap at y = 1.45 .. 1.55
    occ[29:31, 70:72] = False
    grid = OccupancyGrid(occ, 0.05)
    r = make_planner("improved", grid, None, 0.02).plan((0.525, 1.475), (5.525, 1.475))
    legs = np.hypot(*np.diff(r.raw_points, axis=0).T)
    mids = 0.5 * (r.raw_points[1:] + r.raw_points[:-1])
    assert legs[mids[:, 0] < 2.5] == pytest.approx(0.2)  # open: l_max
    before_wall = (mids[:, 0] > 3.1) & (mids[:, 0] < 3.5)
    near = legs[before_wall]
    assert near.size >= 2 and np.all(near < 0.2 - 1e-6)  # wall ahead: shorter steps,
    assert np.all(np.diff(near) <= 1e-9) and near[-1] == pytest.approx(0.1)  # down to l_min


def test_long_steps_never_jump_a_thin_wall():
    occ = np.zeros((40, 80), dtype=bool)  # 4 m x 2 m
    occ[5:40, 40] = True  # one cell thick, a gap at the bottom
    grid = OccupancyGrid(occ, 0.05)
    r = make_planner("improved", grid, None, 0.01).plan((1.0, 1.5), (3.0, 1.5))
    assert_collision_free(grid, r.path.points, 0.01)
    assert_collision_free(grid, r.raw_points, 0.01)
    assert r.path.points[:, 1].min() < 0.25  # went round the wall's end


@pytest.mark.parametrize("gap_col", [61, 60])
def test_passage_narrower_than_the_lattice(gap_col):
    """A passage one cell wide (after inflation), off (61) or on (60) the lattice through the start."""
    res = 0.05
    occ = np.zeros((60, 120), dtype=bool)
    occ[30:33, :] = True
    # gap of 9 cells: with R = 0.2 (4 cells) only its middle cell is free
    occ[30:33, gap_col - 4: gap_col + 5] = False
    grid = OccupancyGrid(occ, res)
    pg = PlanningGrid(grid, R)
    assert pg.free[31, gap_col] and not pg.free[31, gap_col - 1] and not pg.free[31, gap_col + 1]
    start = ((50 + 0.5) * res, (10 + 0.5) * res)
    goal = ((70 + 0.5) * res, (50 + 0.5) * res)
    a = make_planner("astar", grid, None, R).plan(start, goal)
    r = make_planner("improved", grid, None, R).plan(start, goal)
    assert not r.fallback  # the boundary band threads it
    assert_collision_free(grid, r.path.points, R)
    assert r.metrics.length_m <= a.metrics.length_m * 1.02


def _l_corridor():
    """An L-shaped corridor 5 cells wide: centre line (13..37, 23) then (37, 23..47), whose
    clearance is 0.15 m; the inner corner is 0.21 m from the turn."""
    occ = np.ones((60, 60), dtype=bool)
    occ[21:26, 10:40] = False
    occ[21:51, 35:40] = False
    return OccupancyGrid(occ, 0.05)


# radius 0.144: the legs have 6 mm to spare, no curve fits, the corner is kept;
# radius 0.10: the first cuts reach the inner corner, a tighter one fits
@pytest.mark.parametrize("radius, expect_kept", [(0.144, 1), (0.10, 0)])
def test_corners_are_tightened_or_kept_never_colliding(radius, expect_kept):
    grid = _l_corridor()
    pg = PlanningGrid(grid, radius)
    kp = np.array([[13.5, 23.5], [37.5, 23.5], [37.5, 47.5]])
    pts_c, kept = smooth(kp, pg, handle_ratio=0.5, max_cut_m=0.8, spacing_m=0.05)
    assert kept == expect_kept
    pts = pg.to_world(pts_c)
    assert_collision_free(grid, pts, radius)
    turn = np.abs(heading_changes(pts))
    if expect_kept:
        assert turn.max() == pytest.approx(math.pi / 2)  # the corner itself
    else:
        assert turn.max() < math.radians(30)  # a (tight) curve
    # end to end: the planner's output in this corridor
    r = make_planner("improved", grid, None, radius).plan(pg.to_world(kp[0]), pg.to_world(kp[-1]))
    assert_collision_free(grid, r.path.points, radius)
    assert r.kept_corners == expect_kept


def test_bezier_corners_have_continuous_tangents():
    occ = np.zeros((100, 100), dtype=bool)  # 5 m x 5 m
    occ[:70, 40:60] = True  # a block forcing one turn around its top
    grid = OccupancyGrid(occ, 0.05)
    start, goal = (1.0, 0.5), (4.0, 0.5)
    smoothed = make_planner("improved", grid, None, R).plan(start, goal)
    sharp = make_planner("improved", grid, None, R, smooth=False).plan(start, goal)
    assert smoothed.kept_corners == 0
    assert np.abs(heading_changes(sharp.path.points)).max() > math.radians(60)
    # dense samples, no kinks: the heading changes little from one sample to the next
    assert np.abs(heading_changes(smoothed.path.points)).max() < math.radians(20)
    assert smoothed.metrics.max_curvature_inv_m < sharp.metrics.max_curvature_inv_m
    assert smoothed.metrics.length_m < sharp.metrics.length_m
    assert smoothed.metrics.turning_points == sharp.metrics.turning_points >= 1
    assert_collision_free(grid, smoothed.path.points, R)


def test_key_points_are_fewer_and_on_free_segments():
    grid = random_rectangles(12, width_m=6, height_m=6, n_rects=20, keep_free=[(0.6, 0.6, 0.4), (5.4, 5.4, 0.4)])
    a = make_planner("astar", grid, None, R).plan((0.6, 0.6), (5.4, 5.4))
    r = make_planner("improved", grid, None, R, smooth=False).plan((0.6, 0.6), (5.4, 5.4))
    assert len(r.path.key_points) < len(a.path.key_points)
    assert_collision_free(grid, r.path.key_points, R)
    assert r.metrics.turning_points <= len(r.path.key_points) - 2


def test_planner_accepts_a_new_grid_cheaply_built():
    grid = random_rectangles(2, width_m=5, height_m=5, n_rects=10, keep_free=[(0.6, 0.6, 0.4), (4.4, 4.4, 0.4)])
    first = make_planner("improved", grid, None, R).plan((0.6, 0.6), (4.4, 4.4))
    # a costmap update: an obstacle dropped on the old path
    occ = grid.occupied.copy()
    mid = first.path.points[len(first.path.points) // 2]
    ix, iy = grid.world_to_cell(mid)
    occ[iy - 3: iy + 4, ix - 3: ix + 4] = True
    costmap = grid.with_occupied(occ)
    second = make_planner("improved", costmap, None, R).plan((0.6, 0.6), (4.4, 4.4))
    assert_collision_free(costmap, second.path.points, R)
    assert np.min(np.hypot(*(second.path.points - mid).T)) > R


def _bezier(p0, p1, p2, p3, t):
    """Eq. 5, written out: B(t) = (1-t)^3 P0 + 3(1-t)^2 t P1 + 3(1-t) t^2 P2 + t^3 P3."""
    t = t[:, None]
    return (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t ** 2 * p2 + t ** 3 * p3


def _to_segment(pts, a, b):
    t = np.clip((pts - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.hypot(*(pts - (a + t[:, None] * (b - a))).T)


@pytest.mark.parametrize("turn_deg, h", [(90.0, 0.5), (45.0, 0.3), (120.0, 0.6)])
def test_a_corner_is_cut_by_the_cubic_bezier_of_eq_5(turn_deg, h):
    grid = OccupancyGrid(np.zeros((200, 200), dtype=bool), 0.05)  # free: no curve is tightened
    pg = PlanningGrid(grid, 0.1)
    a = math.radians(turn_deg)
    k = np.array([100.0, 100.0])
    u_in, u_out = np.array([1.0, 0.0]), np.array([math.cos(a), math.sin(a)])
    kp = np.array([k - 40 * u_in, k, k + 40 * u_out])
    cut_m = 0.8
    pts, kept = smooth(kp, pg, handle_ratio=h, max_cut_m=cut_m, spacing_m=0.05)
    assert kept == 0
    d = cut_m / grid.resolution  # 16 cells: below half of either 40-cell leg
    p0, p1, p2, p3 = k - d * u_in, k - (1 - h) * d * u_in, k + (1 - h) * d * u_out, k + d * u_out
    curve = _bezier(p0, p1, p2, p3, np.linspace(0.0, 1.0, 20001))
    on_curve = np.hypot(*(pts[:, None, :] - curve[None]).transpose(2, 0, 1)).min(axis=1)
    on_legs = np.minimum(_to_segment(pts, kp[0], p0), _to_segment(pts, p3, kp[2]))
    # every point is on eq. 5's curve or a leg (to 1 mm: a chord between two samples may be split)
    assert np.minimum(on_curve, on_legs).max() < 0.02
    # and the curve is all there: no part of it is further than the output spacing from a point
    gap = np.hypot(*(curve[::50, None, :] - pts[None]).transpose(2, 0, 1)).min(axis=1)
    assert gap.max() <= 1.0 + 1e-9  # 0.05 m = one cell
    assert (on_curve < 2e-3).sum() > 10  # (this test is about the curve, not the legs)


# ---------------------------------------------------------------- eq. 4 as written (issue 15)
def test_steps_follow_eq_4_on_any_heading_not_a_lattice():
    grid = OccupancyGrid(np.zeros((60, 120), dtype=bool), 0.05)  # 6 m x 3 m, open
    planner = make_planner("improved", grid, None, 0.1, smooth=False)
    for goal in ((5.0, 2.2), (2.5, 2.5), (5.5, 0.9)):  # 17.7 deg, 45 deg, -6.3 deg from the start
        start = np.array([0.5, 0.75])
        r = planner.plan(start, goal)
        legs = r.step_lengths_m
        assert legs[:-1] == pytest.approx(0.2)  # open space: f * l_max clamped to l_max, any heading
        assert 0 < legs[-1] <= 0.2 + 1e-9  # the last step lands on the goal point
        u = (np.asarray(goal) - start) / np.hypot(*(np.asarray(goal) - start))
        off = (r.raw_points - start) @ np.array([-u[1], u[0]])
        assert np.abs(off).max() < 1e-9  # every node on the straight line: no snapping


def test_steps_between_l_min_and_l_max_occur_where_eq_4_says():
    occ = np.zeros((60, 120), dtype=bool)
    occ[:, 70:72] = True  # a wall with a gap, as in the test above
    occ[29:31, 70:72] = False
    grid = OccupancyGrid(occ, 0.05)
    r = make_planner("improved", grid, None, 0.02).plan((0.525, 1.475), (5.525, 1.475))
    legs = r.step_lengths_m[:-1]
    assert np.all((legs >= 0.1 - 1e-9) & (legs <= 0.2 + 1e-9))
    # a lattice of 0.1 m gives only 0.1, 0.2 (axis) and 0.141 (diagonal); eq. 4 gives more values
    inner = legs[(legs > 0.1 + 1e-6) & (legs < 0.2 - 1e-6)]
    assert inner.size >= 1 and np.all(np.abs(inner - 0.1 * np.sqrt(2)) > 1e-3)


@pytest.mark.parametrize("name", ["lab", "paper_grid", "maze"])
def test_bundled_maps_steps_within_bounds_and_collision_free(name):
    from robotnav.maps.bundled import TASKS, bundled_map_path
    from robotnav.maps.io import load_map
    from robotnav.planning.base import steps_within

    grid = load_map(bundled_map_path(name))
    radius = 0.23  # footprint 0.18 m + margin 0.05 m
    p = PlannerParams()
    r = make_planner("improved", grid, p, radius).plan(*TASKS[name])
    assert not r.fallback
    assert steps_within(r.step_lengths_m, p) >= 0.9
    assert len(r.step_lengths_m) == len(r.raw_points) - 1 == r.metrics.path_nodes - 1
    assert_collision_free(grid, r.raw_points, radius)  # every search step (densified) is free
    assert_collision_free(grid, r.path.points, radius)


def test_a_free_band_thinner_than_a_cell_uses_the_reported_fallback():
    """The gap's free band (clearance > radius) is a sliver well under a cell wide: no heading's
    step fits in it, so the grid A* runs and says so; the path is still collision-free."""
    res = 0.05
    occ = np.zeros((60, 120), dtype=bool)
    occ[30:33, :] = True
    occ[30:33, 56:64] = False  # 8 cells: the middle is 0.2 m from both sides' cell centres
    grid = OccupancyGrid(occ, res)
    radius = 0.199
    start, goal = (3.0, 0.5), (3.0, 2.5)
    a = make_planner("astar", grid, None, radius).plan(start, goal)
    r = make_planner("improved", grid, None, radius).plan(start, goal)
    assert r.fallback
    assert_collision_free(grid, r.path.points, radius)
    assert r.metrics.length_m <= a.metrics.length_m * 1.02
