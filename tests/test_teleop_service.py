"""Teleop of the service: ``teleop`` / ``teleop_end`` requests, answered by the control loop, on
the simulated robot on a simulated clock (no wall-clock waits). The robot starts facing the lab's
west wall (its face at x = 0.075 m) from 0.8 m."""

import math

import numpy as np
import pytest

from robotnav.core.types import ZERO_TWIST

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
START = (0.8, 1.0, math.pi)


@pytest.fixture
def svc():
    from robotnav.config import load_config
    from robotnav.core.clock import SimClock
    from robotnav.core.types import Pose2D
    from robotnav.maps.io import load_map
    from robotnav.planning import inflation_radius_m
    from robotnav.runtime.goal_check import GoalCheck
    from robotnav.runtime.notify import Notifier
    from robotnav.runtime.service import Service
    from robotnav.runtime.stack import MissionPlan
    from robotnav.runtime.wiring import build_drivers, build_stack
    from robotnav.sim.realtime import WorldClock
    from robotnav.sim.world import RobotSpec, World

    cfg = load_config(ROOT / "config/sim.yaml")
    grid = load_map(ROOT / "config/maps/lab.yaml")
    start = Pose2D(*START)
    world = World(grid, RobotSpec.from_config(cfg), start, params=cfg.sim, rng=np.random.default_rng(0), t0=0.0)
    clock = WorldClock(world, SimClock())
    drivers = build_drivers(cfg, clock, world=world, seed=0)
    stack = build_stack(cfg, grid, drivers, initial_pose=start, t0=clock.now(), mission=MissionPlan(()),
                        deterministic=True, mode="dwa")
    drivers.open_all()
    stack.cancel()
    s = Service(stack=stack, clock=clock, rate_hz=cfg.loop.rate_hz, goal_check=GoalCheck(grid, inflation_radius_m(cfg)),
                notifier=Notifier.from_environ({}), map_path="lab", pose_known=True)
    s.world = world
    run_for(s, 1.0)  # sensors up, ready
    yield s
    stack.navigator.close()
    drivers.close_all()


def run_for(s, dt):
    """``dt`` of simulated time in control cycles (each ``loop.run`` starts with a cycle at now)."""
    t_end = s.clock.now() + dt - 1e-9
    while s.clock.now() < t_end:
        s.loop.run(max_cycles=2)


def ask(s, *reqs, dt=0.05):
    """Requests answered in the next cycle, then ``dt`` of simulated time."""
    futs = [s.submit(r) for r in reqs]
    s.loop.run(max_cycles=1)
    run_for(s, dt)
    return [f.result(timeout=0) for f in futs]


def drive(s, vx=0.0, vy=0.0, wz=0.0, session="a"):
    """One teleop message, then 0.1 s (the client's rate)."""
    return ask(s, {"cmd": "teleop", "session": session, "vx": vx, "vy": vy, "wz": wz}, dt=0.1)[0]


def test_teleop_takes_over_pauses_navigation_and_drives_through_the_safety_layer(svc):
    goal = ask(svc, {"cmd": "goto", "x": 1.5, "y": 1.5})[0]
    assert goal["ok"]
    r = drive(svc, vx=5.0)  # far over the limit
    assert r["ok"] and r["teleop"]["lease"]["session"] == "a"
    assert svc.book.last_ended().outcome == "cancelled" and "teleop" in svc.book.last_ended().reason
    st = ask(svc, {"cmd": "status"}, {"cmd": "goto", "x": 1.5, "y": 1.5})
    assert st[0]["status"]["state"] == "teleop" and st[0]["status"]["teleop"]["session"] == "a"
    assert st[1]["code"] == "busy" and "teleop" in st[1]["error"]  # no goals while teleop drives
    x0 = svc.world.pose.x
    seen = []
    for _ in range(60):  # 6 s of holding "forward" at 5 m/s
        r = drive(svc, vx=5.0)
        seen.append(r["teleop"])
        assert r["teleop"]["sent"]["vx"] <= 0.5 + 1e-9  # limits.max_vx_mps
        assert svc.world.pose.x > 0.075 + 0.18  # the footprint never reaches the wall
    assert svc.world.pose.x < x0 - 0.3  # forward is base_link +x: towards the wall (map -x)
    assert any(t["safety_cause"].startswith("obstacle in stop zone") for t in seen)
    assert min(t["nearest"]["distance_m"] for t in seen) > 0.18


def test_the_lease_stops_the_robot_after_its_deadman_and_ends_after_a_second(svc):
    drive(svc, vy=0.3)
    for _ in range(10):
        r = drive(svc, vy=0.3)
    assert r["teleop"]["sent"]["vy"] == pytest.approx(0.3)
    run_for(svc, 0.45)  # 0.55 s since the last message: past the 0.5 s deadman
    assert svc.stack.manual_twist == ZERO_TWIST and svc.teleop is not None
    run_for(svc, 0.3)  # 0.85 s: braked to a stop (at the acceleration limit)
    assert svc.stack.safety.last_command.vy == 0.0 and svc.teleop is not None
    assert ask(svc, {"cmd": "status"}, dt=0.0)[0]["status"]["teleop"]["deadman"]
    run_for(svc, 0.2)  # over 1 s in all: the client is gone
    assert svc.teleop is None and svc.stack.manual_twist is None
    st = ask(svc, {"cmd": "status"}, {"cmd": "goto", "x": 1.5, "y": 1.5})
    assert st[0]["status"]["state"] != "teleop" and st[1]["ok"]  # navigation takes goals again


def test_one_session_at_a_time_teleop_end_stops_and_estop_wins(svc):
    assert drive(svc, wz=1.0)["ok"]
    r = drive(svc, wz=-1.0, session="b")
    assert not r["ok"] and r["code"] == "busy"
    r = ask(svc, {"cmd": "teleop_end", "session": "a"}, dt=0.4)[0]
    assert r["ended"] and svc.teleop is None
    assert svc.stack.safety.last_command.wz == 0.0  # braked to a stop within 1/3 s (3 rad/s^2)
    assert drive(svc, wz=1.0, session="b")["ok"]  # free for another client now
    ask(svc, {"cmd": "estop"})
    assert svc.teleop is None
    r = drive(svc, wz=1.0, session="b")
    assert r["code"] == "estop"
    bad = ask(svc, {"cmd": "teleop", "session": "", "vx": 0, "vy": 0, "wz": 0},
              {"cmd": "teleop", "session": "c", "vx": "fast", "vy": 0, "wz": 0})
    assert [b["code"] for b in bad] == ["bad_request", "bad_request"]
