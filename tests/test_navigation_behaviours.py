"""The navigator's behaviours one by one (spin, back up, clear and replan, final approach, wait),
the recovery sequence, the navigator's recovery episode end to end with a point robot, and the
bounded path history. No simulator: small grids, fake planner and controller."""

import math

import pytest
from nav_fakes import LIMITS, FakeController, FakePlanner, move, navigator, params, room, view_of

from robotnav.core.types import Pose2D, Twist2D
from robotnav.navigation.behaviours import (
    BackUp,
    BehaviourStatus,
    ClearLayerAndReplan,
    FinalApproach,
    RecoverySequence,
    Replan,
    Spin,
    Wait,
)
from robotnav.navigation.navigator import Goal, PathHistory, Status

RUNNING, SUCCEEDED, FAILED = BehaviourStatus.RUNNING, BehaviourStatus.SUCCEEDED, BehaviourStatus.FAILED
GRID = room(6.0, 4.0)
VIEW = view_of(GRID)


def test_spin_turns_a_full_turn_across_the_wrap_then_asks_for_a_replan():
    b = Spin.from_params(params(), LIMITS, 0.2)
    yaw = 3.0  # close to +pi: the turn crosses the wrap to -pi
    first = b.step(0.0, Pose2D(1, 1, yaw), VIEW)
    assert first.status is RUNNING and first.twist.is_zero()  # settles, latching the start yaw
    n = 0
    while True:
        res = b.step(0.1 * n, Pose2D(1, 1, yaw), VIEW)
        if res.status is not RUNNING:
            break
        assert res.twist == Twist2D(0.0, 0.0, 0.8 * LIMITS.max_wz_radps)
        yaw = math.remainder(yaw + 0.5, 2 * math.pi)
        n += 1
    assert res.status is SUCCEEDED and res.twist.is_zero() and res.replan
    assert n == math.ceil(2 * math.pi / 0.5)  # done exactly when 2 pi have been turned
    assert b.turned_rad == pytest.approx(0.5 * n)


def test_backup_reverses_the_configured_distance_at_the_limited_speed():
    b = BackUp.from_params(params(backup_distance_m=0.3), LIMITS, 0.2)
    pose = Pose2D(3.0, 2.0, 0.0)  # 2.8 m of room behind
    assert b.step(0.0, pose, VIEW).twist.is_zero()
    steps = 0
    while (res := b.step(0.1, pose, VIEW)).status is RUNNING:
        assert res.twist == Twist2D(-0.1, 0.0, 0.0)  # backup_speed_mps, within min_vx_mps
        pose = move(pose, res.twist, 0.1)
        steps += 1
    assert res.status is SUCCEEDED and res.replan and steps in (30, 31)  # 0.3 m at 1 cm a step
    assert 0.3 <= math.hypot(pose.x - 3.0, pose.y - 2.0) < 0.3 + 0.01 + 1e-9


def test_backup_never_reverses_faster_than_the_base_allows():
    slow = type(LIMITS)(**{**vars(LIMITS), "min_vx_mps": -0.04})
    b = BackUp.from_params(params(), slow, 0.2)
    b.step(0.0, Pose2D(3.0, 2.0, 0.0), VIEW)
    assert b.step(0.1, Pose2D(3.0, 2.0, 0.0), VIEW).twist.vx == -0.04


def test_backup_fails_at_once_with_a_wall_behind():
    b = BackUp.from_params(params(), LIMITS, 0.2)
    res = b.step(0.0, Pose2D(0.5, 2.0, 0.0), VIEW)  # the wall's face is 0.45 m behind: too close
    assert res.status is FAILED and res.twist.is_zero() and not res.replan
    turned = BackUp.from_params(params(), LIMITS, 0.2)  # facing the wall: room behind
    assert turned.step(0.0, Pose2D(0.5, 2.0, math.pi), VIEW).status is RUNNING


def test_clear_layer_and_replan_and_plain_replan_finish_in_one_cycle():
    c = ClearLayerAndReplan.from_params(params(), LIMITS, 0.2).step(0.0, Pose2D(), VIEW)
    assert c.status is SUCCEEDED and c.clear_local_layer and c.replan and c.twist.is_zero()
    r = Replan.from_params(params(), LIMITS, 0.2).step(0.0, Pose2D(), VIEW)
    assert r.status is SUCCEEDED and not r.clear_local_layer and r.replan


def test_final_approach_drives_at_the_goal_in_the_body_frame_and_turns_to_its_yaw():
    p = params()
    b = FinalApproach(Goal(2.0, 1.0, 0.5), p, LIMITS)
    # the goal 0.3 m up in the map, the robot facing up: straight ahead in the body frame
    res = b.step(0.0, Pose2D(2.0, 0.7, math.pi / 2), VIEW)
    assert res.status is RUNNING
    assert res.twist.vx == pytest.approx(p.approach_speed_mps) and abs(res.twist.vy) < 1e-9
    assert res.twist.wz == pytest.approx(-LIMITS.max_wz_radps)  # 0.5 - pi/2 = -1.07 rad, x1.5, clipped
    near = b.step(0.0, Pose2D(2.0, 0.9, 0.45), VIEW)  # 10 cm short: speed = gain x distance
    tw = near.twist
    world = move(Pose2D(0, 0, 0.45), Twist2D(tw.vx, tw.vy, 0.0), 1.0)  # velocity in the map frame
    assert world.x == pytest.approx(0.0, abs=1e-12) and world.y == pytest.approx(1.2 * 0.1)
    assert tw.wz == pytest.approx(1.5 * 0.05)
    assert b.step(0.0, Pose2D(2.0, 0.97, 0.46), VIEW).status is SUCCEEDED  # within 5 cm and 0.1 rad
    assert b.step(0.0, Pose2D(2.0, 0.97, 0.2), VIEW).status is RUNNING  # yaw still off
    free = FinalApproach(Goal(2.0, 1.0), p, LIMITS)  # no goal yaw: never turns
    assert free.step(0.0, Pose2D(1.8, 1.0, 0.3), VIEW).twist.wz == 0.0


def test_wait_holds_still_until_ready():
    ready = []
    w = Wait(lambda: bool(ready), "waiting for the first path")
    res = w.step(0.0, Pose2D(), VIEW)
    assert res.status is RUNNING and res.twist.is_zero() and res.reason == "waiting for the first path"
    ready.append(1)
    assert w.step(0.1, Pose2D(), VIEW).status is SUCCEEDED


def test_recovery_sequence_runs_the_behaviours_in_order_for_the_rounds_then_is_exhausted():
    seq = RecoverySequence.from_params(params(recovery_rounds=2), LIMITS, 0.2)
    names = []
    while not seq.exhausted:
        names.append(seq.begin(0.0).name)
        seq.cancel()
    assert names == ["clear", "spin", "backup", "replan"] * 2
    seq.reset()
    assert not seq.exhausted and seq.begin(0.0).name == "clear"
    only = RecoverySequence.from_params(params(recovery_behaviours=("backup", "spin"), recovery_rounds=1),
                                        LIMITS, 0.2)
    assert [only.begin(0.0).name, only.begin(0.0).name] == ["backup", "spin"] and only.exhausted


def test_recovery_sequence_abandons_a_behaviour_that_outlasts_its_timeout():
    seq = RecoverySequence.from_params(params(recovery_behaviours=("spin",), recovery_timeout_s=15.0),
                                       LIMITS, 0.2)
    seq.begin(100.0)
    pose = Pose2D(1, 1, 0)  # the robot does not turn (wheels blocked): the spin never completes
    assert seq.step(100.0, pose, VIEW).status is RUNNING
    assert seq.step(115.0, pose, VIEW).status is RUNNING
    res = seq.step(115.05, pose, VIEW)
    assert res.status is FAILED and "timed out" in res.reason and seq.active is None


def _drive_stuck(nav, pose, t_end, dt=0.1, grid=GRID):
    """Step the navigator with a point robot in an empty room whose DWA always answers a stop (a
    local minimum): returns the commands, one per cycle."""
    out = []
    t = 0.0
    view = view_of(grid)
    while t < t_end:
        cmd = nav.step(t, pose, Twist2D(), view)
        out.append((t, cmd))
        if cmd.status in (Status.FAILED, Status.REACHED):
            break
        pose = move(pose, cmd.twist, dt)
        t = round(t + dt, 9)
    return out


def test_a_stuck_robot_runs_every_recovery_then_fails_and_each_recovery_replans():
    planner = FakePlanner()
    nav = navigator("hybrid", plan_fn=planner, controller=FakeController(ok=False, reason="no admissible"),
                    planner_frequency_hz=0.0, recovery_rounds=1)
    start = Pose2D(2.0, 2.0, 0.0)
    nav.set_goal(Goal(5.0, 2.0), 0.0, start)
    try:
        cmds = _drive_stuck(nav, start, 200.0)
    finally:
        nav.close()
    t_end, last = cmds[-1]
    assert last.status is Status.FAILED and "stuck" in last.reason
    begun = [(t, c.reason) for t, c in cmds if c.status is Status.RECOVERING]
    assert begun[0][1] == "recovery: clear" and begun[0][0] == pytest.approx(10.0)
    assert [c for _, c in cmds if c.clear_local_layer] == [cmds[int(round(begun[0][0] / 0.1))][1]]
    reasons = [r for _, r in begun]
    for r in ("recovery: spin", "recovery: spin done", "recovery: backup", "recovery: backup done",
              "recovery: replan"):
        assert r in reasons
    spins = [c.twist.wz for _, c in cmds if c.reason == "recovery: spin"]
    assert sum(spins) * 0.1 >= 2 * math.pi - 1e-9  # it really turned a full turn
    backs = [c.twist.vx for _, c in cmds if c.reason == "recovery: backup"]
    assert sum(backs) * 0.1 == pytest.approx(-0.3, abs=0.011)
    assert nav.counters["recoveries"] == 4
    tags = [c.start for c in planner.calls]
    assert len(tags) == 1 + 4  # the first plan, then one replan after each recovery
    # each episode starts a full progress window after the previous one ended
    assert t_end > 4 * 10.0


def test_real_progress_starts_the_recovery_sequence_afresh():
    nav = navigator("dwa", controller=FakeController(ok=False), recovery_rounds=1,
                    recovery_behaviours=("replan",))
    pose = Pose2D(1.0, 2.0, 0.0)
    nav.set_goal(Goal(5.0, 2.0), 0.0, pose)
    try:
        view = view_of(GRID)
        nav.step(0.0, pose, Twist2D(), view)
        assert nav.step(10.0, pose, Twist2D(), view).reason == "recovery: replan"
        assert nav.recovery.exhausted
        pose = Pose2D(2.2, 2.0, 0.0)  # 1.2 m closer to the goal: real progress
        assert nav.step(12.0, pose, Twist2D(), view).status is Status.DRIVING
        assert not nav.recovery.exhausted  # afresh: the next stuck episode recovers again
        assert nav.step(22.0, pose, Twist2D(), view).status is Status.RECOVERING
        assert nav.step(32.0, pose, Twist2D(), view).status is Status.FAILED
    finally:
        nav.close()


def test_path_history_is_bounded_and_keeps_the_first_and_the_latest():
    h = PathHistory(keep=3)
    paths = [FakePlanner()(None, (0, 0), (1, i), ()).path for i in range(1, 101)]
    for p in paths:
        h.add(p)
    assert h.count == 100 and len(h.recent) == 3
    assert h.first is paths[0] and h.latest is paths[-1]
    assert list(h) == [paths[0], *paths[-3:]]


def test_navigator_replanning_for_ever_keeps_a_bounded_path_history():
    nav = navigator("hybrid", controller=FakeController(Twist2D(0.0, 0.0, 0.0)), planner_frequency_hz=10.0,
                    history_paths=4, progress_window_s=1e6, replan_min_gain_m=0.0)
    pose = Pose2D(1.0, 2.0, 0.0)
    nav.set_goal(Goal(5.0, 2.0), 0.0, pose)
    try:
        view = view_of(GRID)
        for k in range(600):
            nav.step(0.05 * k, pose, Twist2D(), view)
    finally:
        nav.close()
    assert nav.counters["replans"] > 100
    assert nav.paths.count == nav.counters["replans"] and len(nav.paths.recent) == 4
    assert nav.path is nav.paths.latest


def test_the_recovery_sequence_is_configured_by_name_and_a_wrong_name_is_a_config_error():
    from robotnav.core.configschema import Context, load_section
    from robotnav.core.errors import ConfigError
    from robotnav.navigation.params import NavigationParams

    ctx = Context("robot.yaml")
    p = load_section(NavigationParams, {"recovery_behaviours": ["backup", "spin"]}, ctx, "navigation")
    assert p.recovery_behaviours == ("backup", "spin")
    with pytest.raises(ConfigError, match=r"navigation.recovery_behaviours\[1\]: expected one of clear, spin"):
        load_section(NavigationParams, {"recovery_behaviours": ["spin", "dance"]}, ctx, "navigation")
    with pytest.raises(ConfigError, match="navigation.recovery_behaviours: expected a list of at least one"):
        load_section(NavigationParams, {"recovery_behaviours": []}, ctx, "navigation")
    with pytest.raises(ConfigError, match="navigation.spin_speed_fraction: expected a number > 0 and <= 1"):
        load_section(NavigationParams, {"spin_speed_fraction": 1.5}, ctx, "navigation")
