"""Ray casting agrees with brute-force references: the static grid, moving circles and boxes."""

import math

import numpy as np
import pytest

from robotnav.core.types import Pose2D
from robotnav.maps.generate import Canvas
from robotnav.maps.grid import OccupancyGrid
from robotnav.sim.obstacles import Obstacle, ObstacleSet
from robotnav.sim.params import SimParams
from robotnav.sim.raycast import RayCaster, ray_boxes, ray_circles, raycast, reference_ranges
from robotnav.sim.world import RobotSpec, World

RES = 0.05


def _room() -> OccupancyGrid:
    c = Canvas(8.0, 10.0, RES).border(0.1)
    c.rect(2.6, 5.9, 8.0, 6.1)
    c.box(1.6, 3.4, 1.0, 0.3)
    c.box(4.2, 7.9, 0.3, 1.0)
    c.segment(5.0, 1.0, 7.0, 3.5, 0.12)  # a slanted wall: beams meet it at every angle
    return c.grid()


def _assert_agrees(got, ref, tol):
    np.testing.assert_array_equal(np.isinf(got), np.isinf(ref))
    fin = np.isfinite(ref)
    err = np.abs(got[fin] - ref[fin])
    assert err.max() <= tol, f"worst beam off by {err.max():.4f} m"


# origins off the grid lines: a beam running exactly along a cell edge may take either side
@pytest.mark.parametrize("origin", [(1.013, 1.007), (0.313, 0.304), (4.011, 7.517), (6.213, 2.009),
                                    (2.553, 6.31)])
def test_static_cast_matches_brute_force(origin):
    g = _room()
    angles = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    got = RayCaster.from_grid(g).cast(origin, angles, 12.0)
    ref = reference_ranges(g.blocked, RES, (0.0, 0.0), origin, angles, 12.0)
    _assert_agrees(got, ref, 1e-6)


EDGE_BEAMS = ([[3.95, 8.5], [3.95, 8.5], [4.013, 4.0], [3.95, 1.0], [4.013, 4.0]],
              [3 * math.pi / 2, -math.pi / 2, math.pi, math.pi / 2, 0.0])
EDGE_CAST = """
import json, sys
from robotnav.maps.bundled import bundled_map_path
from robotnav.maps.io import load_map
from robotnav.sim.raycast import RayCaster
origins, angles = json.loads(sys.argv[1])
caster = RayCaster.from_grid(load_map(bundled_map_path("lab")))
print(json.dumps(caster.cast(origins, angles, 12.0).tolist()))
"""


def test_a_beam_along_a_cell_edge_ends_at_the_wall():
    # cos(3*pi/2) is -1.8e-16, not 0: the first beam runs down the grid line x = 3.95 m of the
    # bundled lab map, and the cell walk once stepped back to that line after each safe step,
    # forever. Compiled code cannot be interrupted, so the cast runs in a child with a time limit.
    import json
    import subprocess
    import sys

    from robotnav.maps.bundled import bundled_map_path
    from robotnav.maps.io import load_map

    try:
        out = subprocess.run([sys.executable, "-c", EDGE_CAST, json.dumps(EDGE_BEAMS)], capture_output=True,
                             text=True, timeout=120, check=True).stdout
    except subprocess.TimeoutExpired:
        pytest.fail("a beam along a cell edge never ended")
    got = np.array(json.loads(out))
    g = load_map(bundled_map_path("lab"))
    ref = reference_ranges(g.blocked, g.resolution, (g.origin.x, g.origin.y), np.array(EDGE_BEAMS[0]),
                           np.array(EDGE_BEAMS[1]), 12.0)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, ref, atol=g.resolution)  # either side of the line may be taken


def test_per_beam_origins_max_range_and_start_inside_a_wall():
    g = _room()
    rng = np.random.default_rng(3)
    n = 300
    origins = rng.uniform([0.2, 0.2], [7.8, 9.8], (n, 2))
    angles = rng.uniform(-math.pi, math.pi, n)
    caster = RayCaster.from_grid(g)
    for max_range in (12.0, 1.0):
        got = caster.cast(origins, angles, max_range)
        ref = reference_ranges(g.blocked, RES, (0.0, 0.0), origins, angles, max_range)
        inside = g.blocked[(origins[:, 1] / RES).astype(int), (origins[:, 0] / RES).astype(int)]
        assert np.all(got[inside] == 0.0)
        ok = ~inside
        _assert_agrees(got[ok], ref[ok], 1e-6)
    assert np.isinf(caster.cast((4.0, 3.0), [0.0], 0.5)[0])  # nothing within 0.5 m


def test_outside_the_map_is_solid_and_the_function_form_works():
    g = OccupancyGrid(np.zeros((40, 40), dtype=bool), RES, )  # an empty 2 m x 2 m map
    r = raycast(g.distance, (1.0, 1.0), np.array([0.0, math.pi / 2, math.pi]), 12.0)
    np.testing.assert_allclose(r, [1.0, 1.0, 1.0], atol=1e-9)
    assert RayCaster.from_grid(g).cast((5.0, 5.0), [0.0], 12.0)[0] == 0.0


def _brute_shapes(ox, oy, ang, inside, max_range=12.0, step=1e-3):
    ts = np.arange(0.0, max_range, step)
    out = np.full(len(ang), np.inf)
    for i in range(len(ang)):
        px, py = ox[i] + np.cos(ang[i]) * ts, oy[i] + np.sin(ang[i]) * ts
        j = np.flatnonzero(inside(px, py))
        if j.size:
            out[i] = ts[j[0]]
    return out


def test_ray_circles_and_boxes_match_brute_force():
    rng = np.random.default_rng(11)
    n = 400
    ox, oy = rng.uniform(-3, 3, n), rng.uniform(-3, 3, n)
    ang = rng.uniform(-math.pi, math.pi, n)
    ang[:8] = [0.0, math.pi / 2, math.pi, -math.pi / 2] * 2  # axis-parallel rays (slab edge cases)
    cx, cy, rad = np.array([0.5, -1.5]), np.array([0.2, 1.0]), np.array([0.4, 0.7])
    got = ray_circles(ox[:, None], oy[:, None], np.cos(ang)[:, None], np.sin(ang)[:, None],
                      cx, cy, rad).min(axis=1)

    def in_circles(px, py):
        return ((px - cx[0]) ** 2 + (py - cy[0]) ** 2 <= rad[0] ** 2) | (
            (px - cx[1]) ** 2 + (py - cy[1]) ** 2 <= rad[1] ** 2)

    ref = _brute_shapes(ox, oy, ang, in_circles)
    _assert_agrees(got, ref, 2e-3)

    bx, by, hx, hy = np.array([1.0, -1.0]), np.array([-1.0, 1.5]), np.array([0.3, 0.6]), np.array([0.5, 0.2])
    got = ray_boxes(ox[:, None], oy[:, None], np.cos(ang)[:, None], np.sin(ang)[:, None],
                    bx, by, hx, hy).min(axis=1)

    def in_boxes(px, py):
        return ((np.abs(px - bx[0]) <= hx[0]) & (np.abs(py - by[0]) <= hy[0])) | (
            (np.abs(px - bx[1]) <= hx[1]) & (np.abs(py - by[1]) <= hy[1]))

    ref = _brute_shapes(ox, oy, ang, in_boxes)
    _assert_agrees(got, ref, 2e-3)


def test_world_scan_casts_each_beam_from_its_own_pose_at_its_own_time():
    """The compiled scan = pose history + static cast + every moving shape, beam by beam."""
    shapes = [Obstacle("circle", [[3.0, 4.0], [5.0, 5.0]], radius_m=0.3, speed_mps=0.8, mode="pingpong"),
              Obstacle("box", [[5.0, 2.0], [5.5, 3.0], [4.5, 3.5]], half_x_m=0.3, half_y_m=0.2,
                       speed_mps=1.0, mode="loop", start_delay_s=0.5),
              Obstacle("circle", [[1.0, 7.5], [2.0, 5.5]], radius_m=0.25, speed_mps=0.3, mode="once"),
              Obstacle("box", [[2.0, 8.5]], half_x_m=0.4, half_y_m=0.3)]
    spec = RobotSpec(0.18, "mecanum", 0.0485, 0.095, 0.105, 30.0, 1320)
    w = World(_room(), spec, Pose2D(1.5, 4.5, 0.3), obstacles=shapes,
              params=SimParams(pose_history_s=5.0), rng=np.random.default_rng(2))
    rng = np.random.default_rng(4)
    mount = Pose2D(0.07, -0.03, 0.4)
    near = np.zeros(len(shapes), dtype=int)
    for k in range(1200):  # 12 s: pingpong turns, the loop wraps, "once" arrives
        if k % 40 == 0:
            w.set_wheel_command(rng.uniform(-8.0, 12.0, 4))
        w.step()
        if k % 100 != 99:
            continue
        times = rng.uniform(w.t - 0.3, w.t, 500)  # unsorted on purpose
        ang = rng.uniform(-math.pi, math.pi, 500)
        got = w.scan(times, ang, mount, 12.0)
        x, y, yaw = w.poses_at(times)
        ox = x + np.cos(yaw) * mount.x - np.sin(yaw) * mount.y
        oy = y + np.sin(yaw) * mount.x + np.cos(yaw) * mount.y
        a = yaw + mount.yaw + ang
        static = w.caster.cast(np.stack([ox, oy], axis=-1), a, 12.0)
        ref = np.minimum(static, w.obstacles.ray_ranges_all(ox, oy, a, times))
        ref[ref > 12.0] = np.inf
        _assert_agrees(got, ref, 1e-9)
        for j, o in enumerate(shapes):
            near[j] += int(np.sum(ObstacleSet([o]).ray_ranges_all(ox, oy, a, times) < static))
    assert np.all(near > 20)  # every shape was really in the beams
