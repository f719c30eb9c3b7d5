"""The bundled maps: they load, match their generator, and pose the problems they claim to."""

import importlib.util

import numpy as np
import pytest
from scipy import ndimage

from robotnav.maps.bundled import BUILDERS, MAPS_DIR, TASKS, bundled_map_path
from robotnav.maps.generate import random_rectangles
from robotnav.maps.io import load_map
from robotnav.maps.resample import resampled
from robotnav.planning import make_planner
from robotnav.planning.metrics import densify

R = 0.23  # footprint 0.18 + margin 0.05


def _straight_clearance(grid, a, b):
    pts = densify(np.array([a, b], float), grid.resolution / 4)
    return pts, grid.distance.distance_at(pts)


@pytest.mark.parametrize("name", sorted(BUILDERS))
def test_bundled_map_loads_and_equals_its_generator(name):
    grid = load_map(bundled_map_path(name))
    built = BUILDERS[name]()
    assert grid.resolution == pytest.approx(0.05)
    assert np.array_equal(grid.occupied, built.occupied)
    assert not grid.unknown.any()
    assert (grid.origin.x, grid.origin.y) == pytest.approx((built.origin.x, built.origin.y))
    start, goal = TASKS[name]
    for p in (start, goal):
        assert grid.contains(p) and grid.is_free(p, R)


def test_make_maps_tool_writes_the_committed_files(tmp_path, repo_root):
    spec = importlib.util.spec_from_file_location("make_maps", repo_root / "tools" / "make_maps.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main(["--out", str(tmp_path)]) == 0
    for name in BUILDERS:
        for ext in (".yaml", ".pgm"):
            assert (tmp_path / f"{name}{ext}").read_bytes() == (MAPS_DIR / f"{name}{ext}").read_bytes()


def test_lab_is_the_papers_site():
    grid = load_map(bundled_map_path("lab"))
    assert grid.shape == (200, 160) and grid.width_m == pytest.approx(8) and grid.height_m == pytest.approx(10)
    occ = grid.occupied
    assert occ[0].all() and occ[-1].all() and occ[:, 0].all() and occ[:, -1].all()
    inner = occ.copy()
    inner[:2], inner[-2:], inner[:, :2], inner[:, -2:] = False, False, False, False
    labels, n = ndimage.label(inner)
    sizes = []
    for sl in ndimage.find_objects(labels):
        h = (sl[0].stop - sl[0].start) * grid.resolution
        w = (sl[1].stop - sl[1].start) * grid.resolution
        sizes.append(tuple(sorted((round(w, 2), round(h, 2)))))
    blocks = [s for s in sizes if s[0] == pytest.approx(0.3, abs=0.051) and s[1] == pytest.approx(1.0, abs=0.051)]
    assert len(blocks) == 3 and n == 4  # three blocks and the detour wall
    start, goal = TASKS["lab"]
    _, clear = _straight_clearance(grid, start, goal)
    assert clear.min() <= R  # the straight line is blocked
    r = make_planner("improved", grid, None, R).plan(start, goal)
    assert r.metrics.length_m > 1.08 * np.hypot(*np.subtract(goal, start))  # a detour
    crossing = r.path.points[np.argmin(np.abs(r.path.points[:, 1] - 6.0))]
    assert crossing[0] < 2.6  # through the gap at the west side


def test_paper_grid_pocket_traps_the_straight_line():
    grid = load_map(bundled_map_path("paper_grid"))
    assert grid.width_m == pytest.approx(11) and grid.height_m == pytest.approx(11)
    start, goal = TASKS["paper_grid"]
    assert start == (1.0, 0.0) and goal == (10.0, 10.0)
    pts, clear = _straight_clearance(grid, start, goal)
    first_hit = pts[np.argmax(clear <= R)]
    # the first obstacle met heading straight for the goal is the pocket's back, reached
    # through its opening (between the short west arm and the long east arm, below the back)
    assert 4.3 < first_hit[0] < 9.2 and 5.5 < first_hit[1] < 7.5
    opening = np.array([[x, 5.5 - 0.3] for x in np.linspace(4.6, 8.8, 10)])
    assert grid.is_free(opening, R).all()
    r = make_planner("improved", grid, None, R).plan(start, goal)
    inside = ((r.path.points[:, 0] > 4.3) & (r.path.points[:, 0] < 9.2)
              & (r.path.points[:, 1] > 5.5) & (r.path.points[:, 1] < 7.5))
    assert not inside.any()  # the global plan goes around the pocket


def test_maze_is_a_real_maze_with_margin():
    grid = load_map(bundled_map_path("maze"))
    start, goal = TASKS["maze"]
    r = make_planner("astar", grid, None, 0.18 + 0.2).plan(start, goal)  # 0.2 m spare margin
    assert r.metrics.length_m > 3 * np.hypot(*np.subtract(goal, start))
    assert r.metrics.turning_points >= 20


def test_random_rectangles_is_seeded_and_keeps_discs_free():
    a = random_rectangles(3, keep_free=[(1.0, 1.0, 0.5)])
    b = random_rectangles(3, keep_free=[(1.0, 1.0, 0.5)])
    c = random_rectangles(4, keep_free=[(1.0, 1.0, 0.5)])
    assert np.array_equal(a.occupied, b.occupied) and not np.array_equal(a.occupied, c.occupied)
    assert a.is_free([[1.0, 1.0]], 0.4)[0]
    assert a.occupied.mean() > 0.05


def test_resampled_keeps_obstacles_in_place():
    grid = load_map(bundled_map_path("lab"))
    fine = resampled(grid, 0.025)
    assert fine.shape == (400, 320) and fine.resolution == 0.025
    probe = np.array([[1.6, 3.4], [4.2, 7.9], [3.0, 3.0], [5.0, 6.0]])
    ix, iy = grid.world_to_cell(probe)
    fx, fy = fine.world_to_cell(probe)
    assert np.array_equal(grid.occupied[iy, ix], fine.occupied[fy, fx])
    assert fine.occupied.sum() == 4 * grid.occupied.sum()
