"""``robotnav run``: drive the robot to a goal or through a mission, on the real clock.

    robotnav run --config config/robot.yaml --map MAP.yaml --goal X Y [YAW]
    robotnav run --config config/robot.yaml --mission config/missions/lab_patrol.yaml

With ``--config config/sim.yaml`` the same stack runs against the simulated drivers, paced in
real time.

The whole command runs inside one :class:`robotnav.runtime.lifecycle.Lifecycle`: SIGINT, SIGTERM,
SIGHUP and SIGQUIT, at any moment (also during start-up, while numba loads and the drivers open),
stop the motors first (a STOP frame where the link is up), close the drivers in reverse order of
opening and then the planner, log why, and exit 0 within :data:`HARD_EXIT_AFTER_S` whatever the
loop rate. An exception anywhere takes the same path and exits 1 (a typed error: its status).
"""

from __future__ import annotations

import argparse
import logging
import math
import os

log = logging.getLogger("robotnav.run")

HARD_EXIT_AFTER_S = 1.5
"""If closing the drivers has not finished this long after a stop was asked for, the process ends
anyway (the motors were stopped first): systemd's TimeoutStopSec is 5 s, the goal 2 s."""


def add_parser(sub):
    p = sub.add_parser("run", help="run the navigation stack on the robot (real clock)")
    p.add_argument("--config", default="robot", help="robot configuration: a file or a bundled name (default: %(default)s)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--goal", nargs="+", type=float, metavar="V", help="X Y [YAW] in the map frame")
    g.add_argument("--mission", metavar="FILE", help="mission YAML or a bundled mission's name: map, waypoints, loop")
    p.add_argument("--map", metavar="MAP", help="map YAML or a bundled map's name (required with --goal; a mission names its own)")
    p.add_argument("--initial-pose", nargs="+", metavar="X Y YAW | unknown",
                   help="initial pose estimate (default: the mission's, else 0 0 0); 'unknown': the robot "
                        "first finds itself on the map, turning in place (global localisation)")
    p.add_argument("--sim-start", nargs=3, type=float, metavar=("X", "Y", "YAW"),
                   help="with simulated drivers and an unknown pose: where the simulated robot really starts "
                        "(default: the mission's initial pose)")
    p.add_argument("--state-dir", metavar="DIR",
                   help="where the black box goes by default (DIR/blackbox; default: $STATE_DIRECTORY, else ~/.local/state/robotnav)")
    p.add_argument("--max-cycles", type=int, default=None, help=argparse.SUPPRESS)  # tests
    from robotnav.telemetry.options import add_arguments

    add_arguments(p, blackbox_default="STATE_DIR/blackbox")
    return p


def run(args) -> int:
    from robotnav.runtime.lifecycle import Lifecycle

    with Lifecycle("robotnav run", hard_exit_after_s=HARD_EXIT_AFTER_S, exit_on_signal=True) as lc:
        return _run(args, lc)
    return lc.exit_status  # a stop signal ended start-up


def _run(args, lc) -> int:
    from robotnav.config import load_config
    from robotnav.core import resources
    from robotnav.core.clock import MonotonicClock
    from robotnav.core.errors import UsageError
    from robotnav.core.types import Pose2D
    from robotnav.maps.io import load_map
    from robotnav.planning import inflation_radius_m
    from robotnav.runtime.goal_check import GoalCheck
    from robotnav.runtime.loop import ControlLoop
    from robotnav.runtime.mission_file import load_mission
    from robotnav.runtime.stack import MissionPlan, goals_from
    from robotnav.runtime.wiring import build_drivers, build_stack, start_global_localisation

    cfg = load_config(resources.resolve("config", args.config, "--config"))
    unknown, given = parse_initial_pose(args.initial_pose)
    if args.goal is not None and len(args.goal) not in (2, 3):
        raise UsageError(f"--goal: expected X Y [YAW], got {len(args.goal)} numbers")
    if args.mission:
        mf = load_mission(resources.resolve("mission", args.mission, "--mission"))
        map_path, goals, loop = mf.map, goals_from(mf.waypoints), mf.loop
        init = given or mf.initial_pose or (0.0, 0.0, 0.0)
    else:
        if not args.map:
            raise UsageError("--map: required with --goal (the map the goal is given in)")
        map_path, goals, loop = resources.resolve("map", args.map, "--map"), goals_from([args.goal]), False
        init = given or (0.0, 0.0, 0.0)
    grid = load_map(map_path, unknown_is_occupied=cfg.map.unknown_is_occupied)
    simulated = {cfg.drivers.lidar.backend, cfg.drivers.imu.backend, cfg.drivers.motors.backend} & {"sim"}
    if unknown:
        if simulated and args.sim_start is None and not (args.mission and mf.initial_pose):
            raise UsageError("--sim-start: required with simulated drivers and an unknown pose "
                             "(where the simulated robot starts), unless the mission gives initial_pose")
        true_start = Pose2D(*(args.sim_start or init))
        initial = Pose2D(grid.origin.x, grid.origin.y, 0.0)  # meaningless until localised
    else:
        if args.sim_start is not None:
            raise UsageError("--sim-start: only with --initial-pose unknown")
        true_start = initial = Pose2D(*init)
    for i, g in enumerate(goals):
        if not grid.contains([[g.x, g.y]])[0]:
            raise UsageError(f"goal {i + 1} ({g.x:g}, {g.y:g}) is outside the map {map_path}")
    check = GoalCheck(grid, inflation_radius_m(cfg))
    if not unknown or simulated:  # a start in a wall: exit 2, not a robot stuck for minutes
        check.check_pose((true_start.x, true_start.y))
    if not unknown:
        for i, g in enumerate(goals):  # in an obstacle (exit 2) or cut off from the start (exit 1)
            check.refuse(f"{map_path}: goal {i + 1}", (g.x, g.y), (initial.x, initial.y))
    else:
        for i, g in enumerate(goals):  # in an obstacle: exit 2 (reachability waits for the pose)
            check.refuse(f"{map_path}: goal {i + 1}", (g.x, g.y), None)

    log.info("starting (pid %d): config %s, map %s, %d goal%s", os.getpid(), args.config, map_path,
             len(goals), "" if len(goals) == 1 else "s")
    if simulated:
        from robotnav.sim.realtime import realtime_world_clock

        clock, world = realtime_world_clock(cfg, grid, true_start)
    else:
        clock, world = MonotonicClock(), None
    from robotnav.commands.serve import _state_dir
    from robotnav.telemetry import session as telemetry
    from robotnav.telemetry.options import options_from_args

    topts = options_from_args(args, blackbox_dir=telemetry.default_blackbox_dir(_state_dir(args.state_dir)))
    drivers, tap = telemetry.tap_if_active(topts, build_drivers(cfg, clock, world=world, seed=0))
    # the stack first: its planner process is forked before any driver thread exists
    t0 = clock.now()
    stack = build_stack(cfg, grid, drivers, initial_pose=initial, t0=t0,
                        mission=MissionPlan(goals, loop), deterministic=False)
    lc.closing(stack.navigator.close, "planner")  # closed last
    if unknown:
        start_global_localisation(stack, cfg, grid, clock.now(), threaded=True)
        lc.closing(stack.close_global_localisation, "global localisation")
    body, tel = telemetry.attach(topts, tap, stack, lc, cfg=cfg, grid=grid, now=clock.now, initial_pose=initial,
                                 t0=t0, mission=stack.mission, mode=None, command="run")
    drivers.open_under(lc, stack.stop_motors)
    loop_ = ControlLoop(clock, body, cfg.loop.rate_hz, stop=lc.stop, freeze_gc=True)
    if tel is not None:
        tel.loop = loop_
    if world is not None:
        clock.base.resync()  # real time from the first cycle: no race through the start-up's seconds
    lc.running()
    report = loop_.run(max_cycles=args.max_cycles)
    stack.stop_motors()
    log.info("run ended: %s; %d cycles, p50 %.2f ms, p99 %.2f ms, %d overruns, safety stops %s",
             stack.outcome or "stopped", report.cycles, report.cycle_ms_p50, report.cycle_ms_p99,
             report.overruns, stack.safety.stop_counts())
    return 0 if not stack.outcome.startswith("failed") else 1


def parse_initial_pose(values: list[str] | None) -> tuple[bool, tuple[float, float, float] | None]:
    """``--initial-pose``: (unknown, (x, y, yaw) or None)."""
    from robotnav.core.errors import UsageError

    if values is None:
        return False, None
    if values == ["unknown"]:
        return True, None
    try:
        nums = tuple(float(v) for v in values)
    except ValueError:
        nums = ()
    if len(nums) != 3 or not all(math.isfinite(v) for v in nums):
        raise UsageError(f"--initial-pose: expected X Y YAW (finite numbers) or 'unknown', got {' '.join(values)}")
    return False, (nums[0], nums[1], nums[2])
