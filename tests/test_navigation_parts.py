import math
import os
import threading

import numpy as np
import pytest

from robotnav.core.errors import NoPath
from robotnav.core.types import Path, Pose2D, Twist2D
from robotnav.maps.grid import OccupancyGrid
from robotnav.navigation.local_goal import LocalGoalSelector
from robotnav.navigation.plan_process import ProcessPlanWorker, fork_available
from robotnav.navigation.plan_worker import PlanWorker
from robotnav.navigation.progress import OscillationDamper, ProgressChecker
from robotnav.navigation.tracker import PurePursuit


def l_path():
    xs = np.linspace(0, 4, 81)
    leg1 = np.stack([xs, np.zeros_like(xs)], 1)
    ys = np.linspace(0, 4, 81)[1:]
    leg2 = np.stack([np.full_like(ys, 4.0), ys], 1)
    return Path(np.vstack([leg1, leg2]), key_points=[[0, 0], [4, 0], [4, 4]])


def test_local_goal_is_key_point_within_lookahead_else_carrot_then_advances():
    sel = LocalGoalSelector(l_path(), lookahead_m=1.0, reached_m=0.3)
    g = sel.update((0.0, 0.0))
    assert np.allclose(g, [1.0, 0.0], atol=0.06)  # key point (4, 0) is beyond the lookahead
    g = sel.update((3.3, 0.0))
    assert np.allclose(g, [4.0, 0.0])  # the corner key point, now within the lookahead
    g = sel.update((3.9, 0.1))  # passing the corner: next key point
    assert g[0] == 4.0 and g[1] > 0.5
    g = sel.update((4.0, 3.5))
    assert np.allclose(g, [4.0, 4.0])  # the last local goal is the goal itself
    assert abs(sel.distance_from_path((4.5, 3.6)) - 0.5) < 1e-9


def test_progress_checker_fires_after_window_without_motion():
    pc = ProgressChecker(10.0, 0.3)
    assert not pc.stuck(0.0, 0, 0)
    assert not pc.stuck(9.9, 0.2, 0)
    assert pc.stuck(10.0, 0.2, 0)
    assert not pc.stuck(10.5, 0.5, 0)  # moved 0.5 m: the window restarts
    assert not pc.stuck(19.0, 0.5, 0) and pc.stuck(20.5, 0.55, 0)


def test_oscillation_damper_detects_flip_flop_and_holds_direction():
    d = OscillationDamper(window_s=3.0, flips=4, hold_s=1.0)
    out = [d.apply(0.1 * i, Twist2D(0.2, 0, 0.8 if i % 2 else -0.8)) for i in range(12)]
    assert d.detections >= 1
    wz = [o.wz for o in out[5:15]]
    signs = {math.copysign(1, w) for w in wz if abs(w) > 1e-9}
    assert len(signs) <= 1  # no more reversals while damped
    assert all(o.vx == 0.2 for o in out[:4])  # the steady component is untouched before detection


def test_plan_worker_deterministic_latency_and_errors():
    w = PlanWorker(deterministic=True, latency_s=0.1)
    gate = threading.Event()

    def slow():
        gate.wait(5)
        return "path"

    assert w.submit(0.0, slow, tag="new goal")
    assert not w.submit(0.0, slow)  # one at a time
    assert w.poll(0.05) is None  # not due yet in sim time, whatever the worker does
    gate.set()
    assert w.poll(0.1) == ("path", "new goal")  # due: waits for the worker if needed
    w.submit(1.0, lambda: 1 / 0)
    out, _ = w.poll(1.2)
    assert isinstance(out, ZeroDivisionError)
    w.close()


def test_pure_pursuit_follows_path_holonomic():
    pp = PurePursuit(LocalGoalSelector(l_path(), 1.0, 0.3), 0.4, 0.5, 1.5, holonomic=True)
    tw = pp.command(Pose2D(1.0, 0.2, 0.0))
    assert tw.vx > 0.3 and tw.vy < -0.2  # forward and back towards the path (right = -y)
    assert math.hypot(tw.vx, tw.vy) <= 0.5 + 1e-9
    on_path = pp.command(Pose2D(1.5, 0.0, 0.0))
    assert on_path.vx == pytest.approx(0.5) and abs(on_path.vy) < 1e-9  # straight: full speed
    corner = pp.command(Pose2D(3.7, 0.0, 0.0))
    assert math.hypot(corner.vx, corner.vy) < 0.2  # slows for the right-angle turn ahead


def _count_plan(grid, start, goal, dyn):
    """A stand-in planner: what it was given, as a value (or the planner's typed failures)."""
    if goal == (9.0, 9.0):
        raise NoPath("no way through")
    if goal == (6.0, 6.0):
        os._exit(3)  # the planner process dies
    return int(grid.occupied.sum()), int(grid.unknown.sum()), start, goal, dyn, os.getpid()


@pytest.mark.skipif(not fork_available(), reason="needs fork")
def test_process_plan_worker_latency_results_errors_and_a_dead_child():
    occ = np.zeros((30, 20), bool)
    occ[3, 4] = occ[10, 11] = True
    unk = np.zeros_like(occ)
    unk[0, :5] = True
    grid = OccupancyGrid(occ, 0.05, unknown=unk)
    w = ProcessPlanWorker(deterministic=True, latency_s=0.1, plan_fn=_count_plan)
    try:
        assert w.submit_plan(0.0, grid, (0.1, 0.2), (0.5, 0.6), ((1.0, 1.0, 0.2),), tag="new goal")
        assert w.busy and not w.submit_plan(0.0, grid, (0, 0), (1, 1), ())  # one at a time
        assert w.poll(0.05) is None  # not due yet in sim time
        out, tag = w.poll(0.1)
        assert tag == "new goal" and out[:5] == (2, 5, (0.1, 0.2), (0.5, 0.6), ((1.0, 1.0, 0.2),))
        assert out[5] != os.getpid()  # planned in another process
        w.submit_plan(1.0, grid, (0, 0), (9.0, 9.0), ())
        out, _ = w.poll(1.1)
        assert isinstance(out, NoPath) and "no way through" in str(out)
        w.submit_plan(2.0, grid, (0, 0), (6.0, 6.0), ())
        out, _ = w.poll(2.1)
        assert isinstance(out, RuntimeError) and "exit code 3" in str(out)
        w.submit_plan(3.0, grid, (0, 0), (0.5, 0.5), ())  # a new child takes over
        out, _ = w.poll(3.1)
        assert out[:2] == (2, 5)
    finally:
        w.close()
    assert not w.busy


def test_points_at_matches_point_at():
    sel = LocalGoalSelector(l_path(), lookahead_m=1.0, reached_m=0.3)
    s = np.concatenate([np.linspace(-1.0, 9.0, 97), [0.0, 4.0, 8.0]])
    assert np.array_equal(sel.points_at(s), np.array([sel.point_at(v) for v in s]))


def test_wait_due_waits_only_for_a_due_plan_and_leaves_the_answer_to_poll():
    w = PlanWorker(deterministic=True, latency_s=0.1)
    gate = threading.Event()
    w.submit(0.0, lambda: gate.wait(5) and "path", tag="t")
    w.wait_due(0.05)  # not due: returns at once although the worker is blocked
    assert w.busy
    threading.Timer(0.05, gate.set).start()
    w.wait_due(0.1)  # due: returns once the worker has finished
    assert w._pending[1].done() and w.busy  # finished, not yet taken: poll takes it
    assert w.poll(0.1) == ("path", "t")
    w.wait_due(0.2)  # nothing pending
    w.close()


@pytest.mark.skipif(not fork_available(), reason="needs fork")
def test_process_wait_due_returns_with_the_answer_in_the_pipe_or_the_child_gone():
    grid = OccupancyGrid(np.zeros((10, 10), bool), 0.05)
    w = ProcessPlanWorker(deterministic=True, latency_s=0.1, plan_fn=_count_plan)
    try:
        w.submit_plan(0.0, grid, (0, 0), (0.5, 0.5), ())
        w.wait_due(0.1)
        assert w._conn.poll(0.0) and w.busy  # answered, not read
        assert w.poll(0.1)[0][:2] == (0, 0)
        w.submit_plan(1.0, grid, (0, 0), (6.0, 6.0), ())  # the child dies
        w.wait_due(1.1)  # returns (EOF), no exception
        out, _ = w.poll(1.1)
        assert isinstance(out, RuntimeError)
    finally:
        w.close()


@pytest.mark.skipif(not fork_available() or not hasattr(os, "SCHED_BATCH"), reason="needs fork and SCHED_BATCH")
def test_the_planner_child_is_niced_and_batch_scheduled_so_its_wake_up_does_not_preempt_the_loop():
    grid = OccupancyGrid(np.zeros((10, 10), bool), 0.05)
    w = ProcessPlanWorker(deterministic=True, latency_s=0.0, plan_fn=_count_plan)
    try:
        w.submit_plan(0.0, grid, (0, 0), (0.5, 0.5), ())
        assert w.poll(0.0) is not None  # answered: the child is past its set-up
        pid = w._proc.pid
        assert os.sched_getscheduler(pid) == os.SCHED_BATCH
        assert os.getpriority(os.PRIO_PROCESS, pid) >= 10
    finally:
        w.close()
