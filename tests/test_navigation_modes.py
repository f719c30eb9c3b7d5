"""Each navigation mode's decisions, with the Navigator built from fakes (no simulator): what it
plans on and with which obstacles, when it replans, how it drives, what it does without a path;
and the navigator's shared rules (wait for the first path, goal check, final approach)."""

import math

import numpy as np
import pytest
from nav_fakes import FOOTPRINT_M, LIMITS, FakeController, FakePlanner, navigator, room, view_of

from robotnav.core.errors import ConfigError, NoPath
from robotnav.core.types import Pose2D, Twist2D
from robotnav.navigation.modes import MODES, AStarMode, DWAMode, HybridMode, ImprovedMode
from robotnav.navigation.navigator import Goal, Status

GRID = room(6.0, 4.0)
START = Pose2D(1.0, 2.0, 0.0)
GOAL = Goal(5.0, 2.0)
LATENCY = 0.1  # NavigationParams.plan_latency_s


def _run(nav, cycles, pose=START, dt=0.05, view=None, t0=0.0):
    view = view if view is not None else view_of(GRID)
    return [nav.step(t0 + dt * k, pose, Twist2D(), view) for k in range(cycles)]


@pytest.fixture
def make():
    made = []

    def build(mode, goal=GOAL, **kw):
        kw.setdefault("grid", GRID)
        nav = navigator(mode, **kw)
        made.append(nav)
        nav.set_goal(goal, 0.0, START)
        return nav

    yield build
    for n in made:
        n.close()


def test_modes_are_picked_by_name_with_their_planner():
    assert {n: (m, m.planner) for n, m in MODES.items()} == {
        "hybrid": (HybridMode, "improved"), "astar": (AStarMode, "astar"),
        "improved": (ImprovedMode, "improved"), "dwa": (DWAMode, None)}


def test_every_mode_waits_for_the_first_path_then_drives(make):
    for mode in ("hybrid", "astar", "improved"):
        ctl = FakeController()
        nav = make(mode, controller=ctl)
        first = nav.step(0.0, START, Twist2D(), view_of(GRID))
        assert first.status is Status.PLANNING and first.twist.is_zero()
        assert first.reason == "waiting for the first path"
        assert nav.step(LATENCY - 0.01, START, Twist2D(), view_of(GRID)).status is Status.PLANNING
        drive = nav.step(LATENCY, START, Twist2D(), view_of(GRID))  # the plan is due: drive
        assert drive.status is Status.DRIVING and drive.twist.vx > 0, mode
        assert bool(ctl.calls) == (mode == "hybrid"), mode  # only the hybrid drives with DWA


def test_the_first_plan_is_retried_each_second_while_it_fails(make):
    planner = FakePlanner(fail=NoPath("walled in"))
    nav = make("hybrid", plan_fn=planner)
    cmds = _run(nav, 61)  # 3 s
    assert [round(c.start[0], 1) for c in planner.calls] == [1.0] * 4  # at 0, 1, 2 and 3 s
    assert all(c.status is Status.PLANNING for c in cmds)  # the hybrid keeps trying
    assert nav.counters["plan_failures"] == 3


@pytest.mark.parametrize("mode", ["astar", "improved"])
def test_path_tracking_modes_give_up_when_there_is_no_path(make, mode):
    nav = make(mode, plan_fn=FakePlanner(fail=NoPath("walled in")))
    cmds = _run(nav, 4)
    assert cmds[-1].status is Status.FAILED and "no path" in cmds[-1].reason
    assert cmds[-1].twist.is_zero()


def test_hybrid_plans_on_the_costmap_with_the_moving_obstacles(make):
    planner = FakePlanner()
    nav = make("hybrid", plan_fn=planner)
    costmap = room(6.0, 4.0, boxes=[(3.0, 0.0, 3.2, 1.0)])
    view = view_of(GRID, moving=[(2.5, 3.0, 0.1, 0.0, 0.3)], costmap=costmap)
    nav.step(0.0, START, Twist2D(), view)
    call = planner.calls[0]
    assert call.grid is costmap and call.start == (1.0, 2.0) and call.goal == (5.0, 2.0)
    assert call.dyn == ((2.5, 3.0, 0.3),)  # x, y, radius: eqs. 3-4's obstacles


@pytest.mark.parametrize("mode", ["astar", "improved"])
def test_path_tracking_modes_plan_on_the_static_map_without_obstacles(make, mode):
    planner = FakePlanner()
    nav = make(mode, plan_fn=planner)
    costmap = room(6.0, 4.0, boxes=[(3.0, 0.0, 3.2, 1.0)])
    nav.step(0.0, START, Twist2D(), view_of(GRID, moving=[(2.5, 3.0, 0.1, 0.0, 0.3)], costmap=costmap))
    assert planner.calls[0].grid is GRID and planner.calls[0].dyn == ()


def test_hybrid_replans_periodically(make):
    planner = FakePlanner()
    nav = make("hybrid", plan_fn=planner, controller=FakeController(Twist2D()), planner_frequency_hz=2.0,
               replan_min_gain_m=0.0)
    _run(nav, 83)  # 4.1 s, standing still on the path
    assert len(planner.calls) == 1 + 8  # the first plan, then every 0.5 s (planner_frequency_hz)
    assert nav.counters["replans"] == 9  # each applied plan_latency_s after its request


def test_a_periodic_replan_no_shorter_than_the_clear_path_keeps_it(make):
    planner = FakePlanner()
    nav = make("hybrid", plan_fn=planner, controller=FakeController(Twist2D()), planner_frequency_hz=2.0)
    _run(nav, 83)
    assert len(planner.calls) == 9  # still asked for, every 0.5 s
    first = nav.path
    assert nav.counters["replans"] == 1 and nav.counters["plans_kept"] == 8 and nav.path is first


class DetourFirst(FakePlanner):
    """The first plan goes round by (3, 3.6), the later ones straight (1.1 m shorter)."""

    def __call__(self, grid, start, goal, dynamic_obstacles):
        out = super().__call__(grid, start, goal, dynamic_obstacles)
        if len(self.calls) > 1:
            return out
        from robotnav.core.types import Path

        via = (3.0, 3.6)
        pts = np.vstack([np.linspace(start, via, 40), np.linspace(via, goal, 40)[1:]])
        return type(out)(path=Path(pts, key_points=[start, via, goal]))


def test_a_periodic_replan_that_is_shorter_by_the_margin_replaces_the_path(make):
    nav = make("hybrid", plan_fn=DetourFirst(), controller=FakeController(Twist2D()), planner_frequency_hz=2.0)
    _run(nav, 5)
    assert len(nav.path.key_points) == 3  # the detour
    _run(nav, 20, t0=0.25)
    assert len(nav.path.key_points) == 2 and nav.counters["replans"] == 2  # 1.1 m shorter: applied


def test_a_blocked_path_or_a_replan_for_a_reason_is_never_kept():
    mode = HybridMode(navigator("hybrid").p, controller=None, limits=LIMITS, holonomic=True,
                      footprint_radius_m=FOOTPRINT_M)
    from robotnav.navigation.local_goal import LocalGoalSelector

    path = FakePlanner()(None, (1.0, 2.0), (5.0, 2.0), ()).path
    cur, new = LocalGoalSelector(path, 1.2, 0.35), LocalGoalSelector(path, 1.2, 0.35)
    xy = (1.0, 2.0)
    clear = view_of(GRID)
    blocked = view_of(GRID, costmap=room(6.0, 4.0, boxes=[(2.4, 1.8, 2.6, 2.2)]))
    assert mode.keeps_path("periodic", cur, new, xy, clear)
    assert not mode.keeps_path("periodic", cur, new, xy, blocked)
    assert not mode.keeps_path("strayed from the path", cur, new, xy, clear)
    assert not mode.keeps_path("path blocked", cur, new, xy, clear)
    # off the path after a dodge (farther than key_point_reached_m): the straight line back to the
    # current path may cross a wall, so its remaining length is no ground to keep it
    assert mode.keeps_path("periodic", cur, new, (2.0, 2.3), clear)
    assert not mode.keeps_path("periodic", cur, new, (2.0, 2.5), clear)


def test_hybrid_replans_when_the_path_ahead_is_blocked_and_not_when_it_is_clear(make):
    planner = FakePlanner()
    nav = make("hybrid", plan_fn=planner, controller=FakeController(Twist2D()), planner_frequency_hz=0.0)
    _run(nav, 20)
    assert len(planner.calls) == 1  # clear path, no periodic replans: no trigger
    blocked = view_of(GRID, costmap=room(6.0, 4.0, boxes=[(2.4, 1.8, 2.6, 2.2)]))  # 1.5 m ahead
    _run(nav, 6, view=blocked, t0=1.0)  # the check runs every blocked_check_period_s
    assert len(planner.calls) == 2
    far = view_of(GRID, costmap=room(6.0, 4.0, boxes=[(4.2, 1.8, 4.4, 2.2)]))  # beyond blocked_check_m
    nav2 = make("hybrid", plan_fn=FakePlanner(), controller=FakeController(Twist2D()), planner_frequency_hz=0.0)
    _run(nav2, 20, view=far)
    assert len(nav2.plan_fn.calls) == 1


def test_the_blockage_check_runs_at_its_own_period_not_every_cycle():
    mode = HybridMode(navigator("hybrid").p, controller=None, limits=LIMITS, holonomic=True,
                      footprint_radius_m=FOOTPRINT_M)
    from robotnav.navigation.local_goal import LocalGoalSelector

    path = FakePlanner()(None, (1.0, 2.0), (5.0, 2.0), ()).path
    sel = LocalGoalSelector(path, 1.2, 0.35)
    clear = view_of(GRID)
    blocked = view_of(GRID, costmap=room(6.0, 4.0, boxes=[(2.4, 1.8, 2.6, 2.2)]))
    assert mode.replan_reason(0.0, START, sel, 0.0, clear) is None  # checked at 0 s: clear
    assert mode.replan_reason(0.1, START, sel, 0.0, blocked) is None  # not checked before 0.25 s
    assert mode.replan_reason(0.25, START, sel, 0.0, blocked) == "path blocked"


@pytest.mark.parametrize("mode", ["hybrid", "astar", "improved"])
def test_a_robot_off_its_path_replans(make, mode):
    planner = FakePlanner()
    nav = make(mode, plan_fn=planner, controller=FakeController(Twist2D()), planner_frequency_hz=0.0)
    _run(nav, 10)
    assert len(planner.calls) == 1
    _run(nav, 1, pose=Pose2D(2.0, 2.4, 0.0), t0=1.0)  # 0.4 m off: within replan_deviation_m
    assert len(planner.calls) == 1
    _run(nav, 1, pose=Pose2D(2.0, 2.6, 0.0), t0=1.5)
    assert len(planner.calls) == 2 and planner.calls[1].start == (2.0, 2.6)


@pytest.mark.parametrize("mode", ["astar", "improved"])
def test_path_tracking_modes_neither_replan_periodically_nor_on_blockage(make, mode):
    planner = FakePlanner()
    nav = make(mode, plan_fn=planner, controller=FakeController(Twist2D()), planner_frequency_hz=5.0)
    blocked = view_of(GRID, costmap=room(6.0, 4.0, boxes=[(2.4, 1.8, 2.6, 2.2)]))
    _run(nav, 60, view=blocked)
    assert len(planner.calls) == 1


def test_hybrid_drives_dwa_to_the_local_goal_on_the_path(make):
    ctl = FakeController(Twist2D(0.3, 0.05, 0.1))
    nav = make("hybrid", controller=ctl)
    cmds = _run(nav, 3)
    call = ctl.calls[-1]
    assert np.allclose(call.local_goal, [5.0, 2.0], atol=0.06)  # the next key point (Fig. 14), however far
    assert cmds[-1].local_goal == pytest.approx(tuple(call.local_goal))
    assert cmds[-1].twist == Twist2D(0.3, 0.05, 0.1)
    far = math.sqrt(2 * 0.5 * 1.0 * (4.0 - 0.05))  # slowing down for the goal: v^2 = 2 (a/2) d
    assert call.speed_limit == pytest.approx(far)


def test_no_admissible_command_is_a_counted_stop(make):
    nav = make("hybrid", controller=FakeController(ok=False, reason="no admissible trajectory"))
    cmds = _run(nav, 5)
    assert cmds[-1].status is Status.DRIVING and cmds[-1].twist.is_zero()
    assert cmds[-1].reason == "no admissible trajectory"
    assert nav.counters["no_admissible"] == 5 - 2  # the two cycles before the plan was due waited


def test_dwa_mode_never_plans_and_drives_straight_at_the_goal(make):
    planner = FakePlanner()
    ctl = FakeController()
    nav = make("dwa", plan_fn=planner, controller=ctl)
    assert nav.status is Status.DRIVING
    cmds = _run(nav, 40)
    assert planner.calls == [] and all(c.status is Status.DRIVING for c in cmds)
    assert all(np.allclose(c.local_goal, [5.0, 2.0]) for c in ctl.calls) and len(ctl.calls) == 40


@pytest.mark.parametrize("mode", ["astar", "improved"])
def test_path_tracking_modes_follow_the_path_with_pure_pursuit(make, mode):
    ctl = FakeController()
    nav = make(mode, controller=ctl, goal=Goal(5.0, 2.0))
    _run(nav, 3)
    tw = nav.step(0.2, Pose2D(1.5, 2.2, 0.0), Twist2D(), view_of(GRID)).twist  # 0.2 m left of the path
    assert tw.vx > 0.2 and tw.vy < -0.1  # ahead and back towards the path (right = -y)
    assert ctl.calls == []


def test_inside_the_approach_radius_a_holonomic_base_drives_the_final_approach(make):
    ctl = FakeController()
    nav = make("hybrid", controller=ctl)
    _run(nav, 3)
    near = Pose2D(4.7, 2.1, 0.0)
    cmd = nav.step(0.2, near, Twist2D(), view_of(GRID))
    assert cmd.status is Status.APPROACH and cmd.local_goal == (5.0, 2.0)
    assert math.hypot(cmd.twist.vx, cmd.twist.vy) == pytest.approx(0.15)  # approach_speed_mps
    assert math.atan2(cmd.twist.vy, cmd.twist.vx) == pytest.approx(math.atan2(-0.1, 0.3))
    n = len(ctl.calls)
    diff = navigator("hybrid", controller=FakeController(), holonomic=False)
    try:
        diff.set_goal(GOAL, 0.0, START)
        _run(diff, 3)
        assert diff.step(0.2, near, Twist2D(), view_of(GRID)).status is Status.DRIVING  # DWA all the way
    finally:
        diff.close()
    assert len(ctl.calls) == n


def test_at_the_goal_the_navigator_stops_and_reports_reached(make):
    nav = make("dwa", goal=Goal(5.0, 2.0, 0.0))
    cmd = nav.step(0.0, Pose2D(4.97, 2.02, 0.05), Twist2D(), view_of(GRID))
    assert cmd.status is Status.REACHED and cmd.twist.is_zero()
    assert nav.step(0.1, Pose2D(3.0, 2.0, 0.0), Twist2D(), view_of(GRID)).status is Status.REACHED
    nav.set_goal(Goal(5.0, 2.0, math.pi), 0.2, START)  # same place, the other way round: not there yet
    assert nav.step(0.3, Pose2D(4.97, 2.02, 0.05), Twist2D(), view_of(GRID)).status is Status.APPROACH


def test_wiring_builds_the_configured_mode_and_rejects_an_unknown_one():
    import pathlib

    from robotnav.config import load_config
    from robotnav.runtime.stack import MissionPlan
    from robotnav.runtime.wiring import Drivers, build_stack

    cfg = load_config(pathlib.Path(__file__).resolve().parents[1] / "config" / "sim.yaml")
    drivers = Drivers(object(), object(), object())
    for name, cls in MODES.items():
        stack = build_stack(cfg, GRID, drivers, initial_pose=START, t0=0.0, mission=MissionPlan(()),
                            deterministic=True, mode=name)
        try:
            assert type(stack.navigator.mode) is cls and stack.navigator.p.mode == name
        finally:
            stack.close()
    with pytest.raises(ConfigError, match="navigation.mode"):
        build_stack(cfg, GRID, drivers, initial_pose=START, t0=0.0, mission=MissionPlan(()),
                    deterministic=True, mode="wander")


def _busy_view(busy: bool):
    v = view_of(GRID)
    v.busy = busy
    return v


def test_in_busy_cycles_a_plan_is_asked_for_and_applied_a_cycle_later_never_more(make):
    # busy = the cycle processed a new scan (loop.balance_scan_cycles): a request or a result that
    # falls in it waits for the next cycle, and only one cycle, however many are busy. (Times in
    # sixteenths of a second: a request every 8 cycles, its answer due 2 cycles after it.)
    dt = 0.0625

    def run(busy_of_cycle, cycles=80):
        planner = FakePlanner()
        nav = make("hybrid", plan_fn=planner, controller=FakeController(Twist2D()), planner_frequency_hz=2.0,
                   replan_min_gain_m=0.0, plan_latency_s=2 * dt)
        asked, applied = [], []
        for k in range(cycles):
            n_calls, n_replans = len(planner.calls), nav.counters["replans"]
            nav.step(dt * k, START, Twist2D(), _busy_view(busy_of_cycle(k)))
            if len(planner.calls) > n_calls:
                asked.append(k)
            if nav.counters["replans"] > n_replans:
                applied.append(k)
        assert len(applied) >= len(asked) - 1
        gaps = [b - a for a, b in zip(asked, asked[1:], strict=False)]
        return asked, applied, gaps, [b - a for a, b in zip(asked, applied, strict=False)]

    asked, applied, gaps, delays = run(lambda k: False)
    assert asked[:3] == [0, 8, 16] and set(gaps) == {8} and set(delays) == {2}
    asked, applied, gaps, delays = run(lambda k: k % 2 == 0)  # a scan every other cycle
    assert asked[0] == 0 and applied[0] == 2  # the first plan never waits: there is no path yet
    assert all(k % 2 == 1 for k in asked[1:] + applied[1:])  # then the calm cycles take them
    assert set(gaps) <= {8, 9} and set(delays) <= {2, 3}
    asked, applied, gaps, delays = run(lambda k: True)  # a scan in every cycle: one cycle's wait each
    assert asked[0] == 0 and applied[0] == 2
    assert set(gaps[1:]) == {9} and set(delays[1:]) == {3}


def test_in_busy_cycles_a_replan_for_a_reason_does_not_wait(make):
    planner = FakePlanner()
    nav = make("hybrid", plan_fn=planner, controller=FakeController(Twist2D()), planner_frequency_hz=0.0)
    dt, off = 0.0625, Pose2D(START.x + 0.5, START.y + 1.0, 0.0)  # 1 m off the straight path: strayed
    events = []
    for k in range(12):
        n_calls, n_replans = len(planner.calls), nav.counters["replans"]
        nav.step(dt * k, START if k < 5 else off, Twist2D(), _busy_view(True))
        events += [("asked", k)] * (len(planner.calls) - n_calls) + [("applied", k)] * (nav.counters["replans"] - n_replans)
    assert events[:4] == [("asked", 0), ("applied", 2), ("asked", 5), ("applied", 7)]
