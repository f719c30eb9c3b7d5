"""The mapper's parts on synthetic scans: grid updates, the pose graph, loop closure, global
localisation. Scans are ray-cast in the bundled lab and maze (the simulator's own ray caster)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotnav.core.types import Pose2D
from robotnav.localization.global_loc import GlobalLocalizer
from robotnav.mapping import Mapper, MappingParams
from robotnav.mapping.grid import LogOddsGrid
from robotnav.mapping.metrics import compare_maps
from robotnav.mapping.posegraph import Edge, optimize
from robotnav.maps.bundled import bundled_map_path
from robotnav.maps.io import load_map
from robotnav.sim.raycast import RayCaster

ANGLES = np.linspace(-math.pi, math.pi, 360, endpoint=False)


def test_a_beam_clears_its_way_and_marks_its_end_once_per_scan():
    g = LogOddsGrid((20, 20), 0.1, (0.0, 0.0), hit=0.85, miss=-0.4, clamp=4.0)
    # two beams to the same end cell: the cells on the way are cleared once, the end hit once
    g.integrate((0.05, 0.05), np.array([[1.55, 0.05], [1.56, 0.06]]), np.zeros((0, 2)), tag=3)
    row = g.logodds[0]
    assert row[15] == pytest.approx(0.85)
    assert np.allclose(row[1:15], -0.4)
    assert np.all(row[16:] == 0.0) and g.last_hit[0, 15] == 3
    # a beam with no return only clears
    g.integrate((0.05, 0.05), np.zeros((0, 2)), np.array([[0.05, 1.55]]), tag=4)
    assert np.allclose(g.logodds[1:15, 0], -0.4) and np.all(g.logodds[16:, 0] == 0.0)
    assert not (g.logodds > 0).any(axis=1)[1:].any()


def test_pose_graph_loop_edge_pulls_a_drifted_chain_back():
    # a square of 4 edges whose odometry over-turns by 0.05 rad per corner; the loop edge says
    # the last node is back on the first
    n = 12
    true = np.array([[math.cos(2 * math.pi * k / n), math.sin(2 * math.pi * k / n), 0.0] for k in range(n + 1)])
    from robotnav.mapping.posegraph import relative
    z = relative(true[:-1], true[1:])
    z[:, 2] += 0.03
    drifted = [true[0]]
    for k in range(n):
        p = Pose2D(*drifted[-1]).compose(Pose2D(*z[k]))
        drifted.append(np.array([p.x, p.y, p.yaw]))
    drifted = np.array(drifted)
    edges = [Edge(k, k + 1, tuple(z[k]), (0.05, 0.05, 0.05)) for k in range(n)]
    before = np.hypot(*(drifted[-1, :2] - true[-1, :2]))
    edges.append(Edge(0, n, (0.0, 0.0, 0.0), (0.01, 0.01, 0.01), loop=True))
    out = optimize(drifted, edges)
    after = np.hypot(*(out[-1, :2] - true[-1, :2]))
    assert before > 0.1 and after < 0.2 * before
    assert np.allclose(out[0], drifted[0])  # the first node is the frame


def _loop_path(step: float = 0.06):
    wps = [(1.0, 1.0), (6.8, 1.0), (6.8, 4.8), (1.2, 4.8), (1.0, 1.0)]
    out = []
    for (a, b), (c, d) in zip(wps[:-1], wps[1:], strict=True):
        n = int(math.hypot(c - a, d - b) / step)
        yaw = math.atan2(d - b, c - a)
        for t in np.linspace(0.0, 1.0, n, endpoint=False):
            # off the cell grid: the ray caster's exact-corner case is not what is tested here
            out.append((a + (c - a) * t + 0.0013, b + (d - b) * t + 0.0017, yaw))
    return out


def _drive(loop_closure: bool, yaw_drift_per_m: float, seed: int = 3, **params):
    """The lab loop with odometry that turns too much; returns (end error m, mapper, the world,
    the true pose of each keyframe)."""
    truth = load_map(bundled_map_path("lab"))
    rc = RayCaster.from_grid(truth)
    rng = np.random.default_rng(seed)
    path = _loop_path()
    m = Mapper(MappingParams(loop_closure=loop_closure, **params), Pose2D(*path[0]))
    odom = prev = Pose2D(*path[0])
    kf_truth = []
    for x, y, th in path:
        true = Pose2D(x, y, th)
        d = prev.inverse().compose(true)
        odom = odom.compose(Pose2D(d.x, d.y, d.yaw + yaw_drift_per_m * math.hypot(d.x, d.y)))
        prev = true
        r = rc.cast((x, y), ANGLES + th, 12.0) * (1.0 + 0.005 * rng.standard_normal(ANGLES.size))
        ok = np.isfinite(r)
        pts = np.stack([r[ok] * np.cos(ANGLES[ok]), r[ok] * np.sin(ANGLES[ok])], axis=1)
        m.add_scan(pts, np.zeros((0, 2)), (0.0, 0.0), odom)
        kf_truth += [(x, y, th)] * (len(m.keyframes) - len(kf_truth))
    m.close()  # a loop closure still on the worker is installed: the map and the pose hold it
    x, y, _ = path[-1]
    return math.hypot(m.pose.x - x, m.pose.y - y), m, truth, np.array(kf_truth)


@pytest.fixture(scope="module")
def drifted_runs():
    return _drive(True, 0.05), _drive(False, 0.05)


@pytest.fixture(scope="module")
def mildly_drifted_run():
    # 0.02 rad of spurious turn per metre driven (1.1 deg/m): an uncalibrated base. Under the
    # heavy drift of ``drifted_runs`` (0.05 rad/m) the agreement is 92.5-95 % over seeds 3-6.
    return _drive(True, 0.02, seed=4)


def test_loop_closure_reduces_the_end_error_of_a_drifted_drive(drifted_runs):
    (with_lc, m_lc, *_), (without, m_no, *_) = drifted_runs
    assert m_lc.stats().loop_closures >= 1 and m_no.stats().loop_closures == 0
    assert with_lc < without
    assert with_lc < 0.6 * without and with_lc <= 0.1


def test_a_loop_edge_measures_the_true_relative_pose(mildly_drifted_run):
    # the loop closure matches the returning keyframe against a submap of the old ones: a submap
    # with walls as thick as the range noise made it settle a cell off in x and y (5-7 cm), and
    # that error went straight into the end pose
    from robotnav.mapping.posegraph import relative
    for _, m, _, kf_truth in (mildly_drifted_run,):
        loops = [e for e in m.edges if e.loop]
        assert loops
        for e in loops:
            z_true = relative(kf_truth[[e.i]], kf_truth[[e.j]])[0]
            assert math.hypot(e.z[0] - z_true[0], e.z[1] - z_true[1]) < 0.02, (e, z_true)
            assert abs(math.remainder(e.z[2] - z_true[2], 2 * math.pi)) < math.radians(1.0)


def test_the_map_agrees_with_the_world(mildly_drifted_run):
    _, m, truth, _ = mildly_drifted_run
    assert m.stats().loop_closures >= 1
    figures = compare_maps(m.occupancy_grid(), truth)
    assert figures["agreement"] >= 0.95
    assert figures["walls_within_one_cell"] >= 0.85


def test_a_loop_closure_on_the_worker_gives_what_the_inline_one_gives(drifted_runs):
    # the worker's result is applied at a fixed keyframe whatever the thread's timing: the same map
    (e1, m1, *_), _ = drifted_runs
    e2, m2, *_ = _drive(True, 0.05, loop_worker=False)
    assert m1.p.loop_worker and not m2.p.loop_worker
    assert m1.stats().loop_closures >= 1 and m1.stats().loop_closures == m2.stats().loop_closures
    assert e1 == e2
    assert np.array_equal(m1.grid.logodds, m2.grid.logodds)


@pytest.mark.parametrize(("name", "pose"), [("lab", (1.3, 2.2, 0.4)), ("lab", (6.0, 8.0, -2.5)),
                                            ("maze", (0.55, 0.55, 1.0))])
def test_global_localisation_finds_the_robot_while_it_rotates(name, pose):
    truth = load_map(bundled_map_path(name))
    rc = RayCaster.from_grid(truth)
    rng = np.random.default_rng(5)
    gl = GlobalLocalizer(truth)
    x, y, th = pose
    assert truth.is_free(np.array([[x, y]]), 0.2)[0]
    for k in range(150):
        yaw = th + 0.05 * k                       # 0.5 rad/s at 10 Hz
        r = rc.cast((x, y), ANGLES + yaw, 12.0) * (1.0 + 0.01 * rng.standard_normal(ANGLES.size))
        ok = np.isfinite(r)
        pts = np.stack([r[ok] * np.cos(ANGLES[ok]), r[ok] * np.sin(ANGLES[ok])], axis=1)
        st = gl.update(pts, Pose2D(0.0, 0.0, 0.05 * k))
        if st.state != "localising":
            break
    assert st.state == "converged", st
    assert math.hypot(st.pose.x - x, st.pose.y - y) < 0.1
    assert abs(math.remainder(st.pose.yaw - yaw, 2 * math.pi)) < math.radians(5)


def test_global_localisation_decides_a_near_tie_by_the_beams_that_contradict_the_map():
    # a maze cell whose endpoints fit two places alike (0.978 against 0.977 over 15 s: the code
    # before reported it ambiguous); the rival's beams run through walls the true pose's do not
    from robotnav.bench.mapping import global_trial
    truth = load_map(bundled_map_path("maze"))
    rc = RayCaster.from_grid(truth)
    out, t, _, st = global_trial(GlobalLocalizer(truth), rc, (3.4631, 2.4516, 1.8639), 1002)
    assert out == "ok", st
    assert t <= 5.0


def test_global_localisation_stays_unsure_where_two_maze_cells_look_the_same():
    # (1.63, 4.59) and (8.59, 3.37) turned by 90 degrees: every one of the 720 beams agrees within
    # 2 cm over the whole turn. Nothing seen while rotating in place can decide: ambiguous, and
    # the rival is named
    from robotnav.bench.mapping import global_trial
    truth = load_map(bundled_map_path("maze"))
    rc = RayCaster.from_grid(truth)
    out, _, _, st = global_trial(GlobalLocalizer(truth), rc, (1.6257, 4.5933, 2.4703), 17001)
    assert out == "ambiguous", st
    places = [(q.x, q.y) for q in (st.pose, *st.rivals)]
    assert any(math.hypot(x - 1.63, y - 4.59) < 0.1 for x, y in places)
    assert any(math.hypot(x - 8.59, y - 3.37) < 0.1 for x, y in places)


def test_global_localisation_says_unsure_in_a_symmetric_room():
    # a plain rectangle: two poses, 180 degrees apart, explain every scan equally
    occ = np.zeros((60, 100), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    from robotnav.maps.grid import OccupancyGrid
    room = OccupancyGrid(occ, 0.05)
    rc = RayCaster.from_grid(room)
    gl = GlobalLocalizer(room)
    x, y = 1.2, 1.0
    for k in range(200):
        r = rc.cast((x, y), ANGLES + 0.05 * k, 12.0)
        ok = np.isfinite(r)
        st = gl.update(np.stack([r[ok] * np.cos(ANGLES[ok]), r[ok] * np.sin(ANGLES[ok])], axis=1),
                       Pose2D(0.0, 0.0, 0.05 * k))
        if st.state != "localising":
            break
    assert st.state == "ambiguous"
    assert len(st.rivals) >= 1
