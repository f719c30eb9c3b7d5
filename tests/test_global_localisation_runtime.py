"""Global localisation on the robot's side: the stack turns in place until it has found itself on
the map (``robotnav sim --unknown-pose``, ``robotnav run --initial-pose unknown``, ``robotnav pose
--global`` in the service), hands the pose to the EKF, and a place that looks the same from two
poses is reported as ambiguous instead of being driven from a wrong pose."""

import math
import pathlib

import numpy as np
import pytest

from robotnav.config import load_config
from robotnav.core.clock import SimClock
from robotnav.core.types import Pose2D
from robotnav.maps.generate import Canvas
from robotnav.maps.io import load_map
from robotnav.navigation.navigator import Goal
from robotnav.planning import inflation_radius_m
from robotnav.runtime.goal_check import GoalCheck
from robotnav.runtime.loop import ControlLoop
from robotnav.runtime.service import Service
from robotnav.runtime.stack import MissionPlan
from robotnav.runtime.wiring import build_drivers, build_stack, start_global_localisation
from robotnav.sim.realtime import WorldClock
from robotnav.sim.world import RobotSpec, World

ROOT = pathlib.Path(__file__).resolve().parents[1]
MAX_CYCLES = 600  # 30 s of simulated time at 20 Hz: the search's own limit is 20 s


class _Notifier:
    def ready(self, s): pass
    def watchdog(self): pass
    def status(self, s): pass
    def stopping(self, s): pass

    watchdog_interval_s = None


def _robot(grid, true_start: Pose2D, believed: Pose2D, mission=None):
    cfg = load_config(ROOT / "config/sim.yaml")
    world = World(grid, RobotSpec.from_config(cfg), true_start, params=cfg.sim, rng=np.random.default_rng(3), t0=0.0)
    clock = WorldClock(world, SimClock())
    drivers = build_drivers(cfg, clock, world=world, seed=3)
    stack = build_stack(cfg, grid, drivers, initial_pose=believed, t0=clock.now(), mission=mission or MissionPlan(()),
                        deterministic=True)
    drivers.open_all()
    return cfg, world, clock, drivers, stack


def _pose_error(a: Pose2D, b: Pose2D) -> tuple[float, float]:
    return math.hypot(a.x - b.x, a.y - b.y), abs(math.remainder(a.yaw - b.yaw, 2 * math.pi))


def test_the_service_finds_its_pose_on_request_then_takes_goals():
    grid = load_map(ROOT / "config/maps/lab.yaml")
    true_start = Pose2D(1.0, 1.0, 0.4)
    cfg, world, clock, drivers, stack = _robot(grid, true_start, Pose2D(5.0, 8.0, 2.0))
    try:
        stack.cancel()
        svc = Service(stack=stack, clock=clock, rate_hz=cfg.loop.rate_hz,
                      goal_check=GoalCheck(grid, inflation_radius_m(cfg)), notifier=_Notifier(),
                      map_path="lab", pose_known=False,
                      localise=lambda now: start_global_localisation(stack, cfg, grid, now, threaded=False))
        svc.loop.run(max_cycles=20)  # drivers delivering: ready
        refused = svc.submit({"cmd": "goto", "x": 1.5, "y": 1.0})
        started = svc.submit({"cmd": "localise"})
        svc.loop.run(max_cycles=1)
        assert refused.result(timeout=0)["code"] == "pose_unknown"
        assert started.result(timeout=0)["ok"]
        assert svc.status(clock.now())["state"] == "localising"
        turned = 0.0
        yaw0 = world.pose.yaw
        for _ in range(MAX_CYCLES // 2):
            svc.loop.run(max_cycles=2)  # (a run's first cycle is at once, the second a period later)
            turned = max(turned, abs(math.remainder(world.pose.yaw - yaw0, 2 * math.pi)))
            if stack.global_loc is None:
                break
        st = svc.status(clock.now())
        assert st["localization"]["global"]["status"].startswith("converged"), st["localization"]
        assert svc.pose_known and st["state"] == "idle"
        assert turned > 0.1  # it turned in place to look around ...
        assert math.hypot(world.pose.x - true_start.x, world.pose.y - true_start.y) < 0.05  # ... without driving off
        svc.loop.run(max_cycles=10)  # the EKF restarted at the pose found and keeps it
        d, dyaw = _pose_error(stack.localizer.estimate(clock.now()).pose, world.pose)
        assert d < 0.10 and dyaw < math.radians(5)
        goal = svc.submit({"cmd": "goto", "x": 1.5, "y": 1.0})
        svc.loop.run(max_cycles=1)
        assert goal.result(timeout=0)["ok"]
    finally:
        stack.close()
        drivers.close_all()


def _symmetric_room():
    # a plain 4 m x 2.4 m room: every pose fits exactly as well as the pose turned by 180 degrees
    # about the room's centre, so no scan can tell them apart
    return Canvas(4.0, 2.4, 0.05).border(0.1).grid("symmetric")


def test_a_room_that_looks_the_same_from_two_poses_is_ambiguous_and_the_robot_does_not_drive():
    grid = _symmetric_room()
    true_start = Pose2D(1.0, 0.8, 0.3)
    mission = MissionPlan((Goal(3.0, 1.6, None),))
    cfg, world, clock, drivers, stack = _robot(grid, true_start, Pose2D(2.0, 1.2, 0.0), mission)
    try:
        start_global_localisation(stack, cfg, grid, clock.now(), threaded=False)
        ControlLoop(clock, stack, cfg.loop.rate_hz).run(max_cycles=MAX_CYCLES)
        assert stack.finished
        assert stack.outcome.startswith("failed: global localisation ambiguous"), stack.outcome
        assert math.hypot(world.pose.x - true_start.x, world.pose.y - true_start.y) < 0.05
    finally:
        stack.close()
        drivers.close_all()


def test_the_threaded_search_converges_as_the_inline_one_does():
    # the robot's way: the search on a worker thread behind a one-slot mailbox
    grid = load_map(ROOT / "config/maps/lab.yaml")
    true_start = Pose2D(6.0, 2.0, -1.0)
    cfg, world, clock, drivers, stack = _robot(grid, true_start, Pose2D(1.0, 1.0, 0.0))
    try:
        stack.cancel()
        start_global_localisation(stack, cfg, grid, clock.now(), threaded=True)
        session = stack.global_loc
        loop = ControlLoop(clock, stack, cfg.loop.rate_hz)
        for _ in range(MAX_CYCLES):
            loop.run(max_cycles=2)
            if stack.global_loc is None:
                break
        assert stack.global_result.startswith("converged"), stack.global_result
        assert session._worker is None  # joined
        # the pose handed to the EKF is the one found for a scan, carried to now by the odometry
        d, dyaw = _pose_error(stack.localizer.estimate(clock.now()).pose, world.pose)
        assert d < 0.05 and dyaw < math.radians(1.5)
        loop.run(max_cycles=10)
        d, dyaw = _pose_error(stack.localizer.estimate(clock.now()).pose, world.pose)
        assert d < 0.10 and dyaw < math.radians(5)
    finally:
        stack.close()
        drivers.close_all()


@pytest.mark.parametrize("argv, needle", [
    (["run", "--config", "sim", "--map", "lab", "--goal", "2", "1", "--initial-pose", "here"], "--initial-pose"),
    (["run", "--config", "sim", "--map", "lab", "--goal", "2", "1", "--initial-pose", "1", "nan", "0"],
     "--initial-pose"),
    (["run", "--config", "sim", "--map", "lab", "--goal", "2", "1", "--initial-pose", "unknown"], "--sim-start"),
    (["run", "--config", "sim", "--map", "lab", "--goal", "2", "1", "--sim-start", "1", "1", "0"], "--sim-start"),
    (["pose", "--global", "1", "2", "3"], "not both"),
    (["pose", "1", "2"], "X Y YAW"),
])
def test_bad_pose_arguments_are_one_line_and_exit_2(argv, needle, capsys):
    from robotnav.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
