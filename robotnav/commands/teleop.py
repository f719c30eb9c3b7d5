"""``robotnav teleop``: drive the robot from the keyboard (teleop_twist_keyboard's layout, shifted
keys strafe), with a deadman (no key for 0.5 s: zero velocity) and the navigation's safety layer.

    robotnav teleop --config robot|sim [--map MAP] [--initial-pose X Y YAW]
    robotnav teleop --socket PATH          # take over a running `robotnav serve`

Without ``--socket`` it opens the configured drivers itself, exactly as ``robotnav run`` does
(simulated ones in real time with ``--config sim``); with ``--socket`` the service's stack drives
and its navigation is paused while teleop is on. On leaving (Ctrl-C) the robot stops.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys

log = logging.getLogger("robotnav.teleop")

HARD_EXIT_AFTER_S = 1.5  # as robotnav run


def add_parser(sub):
    p = sub.add_parser("teleop", help="drive the robot from the keyboard (deadman, safety layer on)")
    p.add_argument("--config", default="robot", help="robot configuration: a file or a bundled name (default: %(default)s)")
    p.add_argument("--map", metavar="MAP", help="map for localisation (default: the config's map.file)")
    p.add_argument("--initial-pose", nargs=3, type=float, metavar=("X", "Y", "YAW"),
                   help="initial pose in the map (default 0 0 0); with simulated drivers where the robot starts")
    p.add_argument("--socket", metavar="PATH",
                   help="take over a running `robotnav serve` on this socket instead of opening the drivers")
    p.add_argument("--speed", type=float, default=0.2, metavar="MPS", help="initial linear speed, m/s (default %(default)s)")
    p.add_argument("--turn", type=float, default=0.8, metavar="RADPS", help="initial angular speed, rad/s (default %(default)s)")
    p.add_argument("--deadman", type=float, default=0.5, metavar="S",
                   help="no key for this long means zero velocity, s (default %(default)s)")
    p.add_argument("--gamepad", metavar="DEVICE",
                   help="also drive with an evdev gamepad, e.g. /dev/input/event3 (needs evdev): left stick "
                        "drives and strafes, right stick turns, only while L1 (the deadman button) is held")
    p.add_argument("--max-cycles", type=int, default=None, help=argparse.SUPPRESS)  # tests
    return p


def _check(args) -> None:
    from robotnav.core.errors import UsageError

    for name, v, hi in (("--speed", args.speed, 5.0), ("--turn", args.turn, 20.0), ("--deadman", args.deadman, 5.0)):
        if not 0 < v <= hi:
            raise UsageError(f"{name}: expected a number > 0 and <= {hi:g}, got {v:g}")


def run(args) -> int:
    from robotnav.runtime.lifecycle import Lifecycle

    _check(args)
    with Lifecycle("robotnav teleop", hard_exit_after_s=HARD_EXIT_AFTER_S, exit_on_signal=True) as lc:
        return _remote(args, lc) if args.socket else _local(args, lc)
    return lc.exit_status


def _keys_and_screen(lc):
    from robotnav.teleop.screen import Screen, ScreenLog
    from robotnav.teleop.terminal import KeyReader

    keys = KeyReader(sys.stdin.fileno())
    lc.closing(keys.restore, "terminal")
    keys.open()
    screen = Screen(sys.stdout, ansi=sys.stdout.isatty())
    if screen.ansi and sys.stderr.isatty():  # log lines above the screen, not through it
        root = logging.getLogger()
        saved = root.handlers[:]
        fmt = saved[0].formatter if saved else None
        root.handlers[:] = [ScreenLog(screen, fmt)]

        def restore() -> None:
            root.handlers[:] = saved
        lc.closing(restore, "log")
    return keys, screen


def _session(args, limits, clock):
    from robotnav.teleop.deadman import TeleopSession
    from robotnav.teleop.keys import KeyMap

    lin_max = max(limits.max_vx_mps, limits.max_vy_mps)
    return TeleopSession(KeyMap(args.speed, args.turn, lin_max, limits.max_wz_radps), clock, args.deadman)


def _local(args, lc) -> int:
    from robotnav.commands.serve import _map_path
    from robotnav.config import load_config
    from robotnav.core import resources
    from robotnav.core.clock import MonotonicClock
    from robotnav.core.types import Pose2D
    from robotnav.maps.io import load_map
    from robotnav.planning import inflation_radius_m
    from robotnav.runtime.goal_check import GoalCheck
    from robotnav.runtime.loop import ControlLoop
    from robotnav.runtime.stack import MissionPlan
    from robotnav.runtime.wiring import build_drivers, build_stack
    from robotnav.teleop.local import TeleopBody

    cfg = load_config(resources.resolve("config", args.config, "--config"))
    map_path = _map_path(args, cfg)
    grid = load_map(map_path, unknown_is_occupied=cfg.map.unknown_is_occupied)
    initial = Pose2D(*(args.initial_pose or (0.0, 0.0, 0.0)))
    simulated = "sim" in {cfg.drivers.lidar.backend, cfg.drivers.imu.backend, cfg.drivers.motors.backend}
    if simulated:  # the simulated robot starts there: not inside a wall
        GoalCheck(grid, inflation_radius_m(cfg)).check_pose((initial.x, initial.y))
        from robotnav.sim.realtime import realtime_world_clock

        clock, world = realtime_world_clock(cfg, grid, initial)
    else:
        clock, world = MonotonicClock(), None
    log.info("starting (pid %d): config %s, map %s, teleop", os.getpid(), args.config, map_path)
    drivers = build_drivers(cfg, clock, world=world, seed=0)
    # mode dwa: no planner process to fork (the navigator is never stepped while driving by hand)
    stack = build_stack(cfg, grid, drivers, initial_pose=initial, t0=clock.now(), mission=MissionPlan(()),
                        deterministic=False, mode="dwa")
    lc.closing(stack.navigator.close, "planner")
    drivers.open_under(lc, stack.stop_motors)
    gamepad = None
    if args.gamepad:
        from robotnav.teleop.gamepad import open_gamepad

        gamepad = open_gamepad(args.gamepad)
        lc.closing(gamepad.device.close, "gamepad")
    keys, screen = _keys_and_screen(lc)
    body = TeleopBody(stack, _session(args, cfg.limits, clock), keys, screen, gamepad=gamepad)
    loop = ControlLoop(clock, body, cfg.loop.rate_hz, stop=lc.stop)
    lc.running()
    if simulated:
        clock.base.resync()  # real time from the first cycle, not from before the start-up
    loop.run(max_cycles=args.max_cycles)
    stack.manual_twist = None
    stack.stop_motors()
    screen.message(f"teleop ended ({body.quit_reason or 'stopped'}): motors stopped; "
                   f"safety stops {stack.safety.stop_counts()}")
    return 0


def _remote(args, lc) -> int:
    from robotnav.commands._client import connect, request
    from robotnav.core.errors import UsageError

    if args.gamepad:
        raise UsageError("--gamepad: not with --socket yet (drive the service from the keyboard)")
    from robotnav.config import load_config
    from robotnav.core import resources
    from robotnav.core.clock import MonotonicClock
    from robotnav.teleop.remote import run_remote

    # the speed keys are bounded by the robot's limits (the service's safety layer clamps anyway)
    cfg = load_config(resources.resolve("config", args.config, "--config"))
    client = connect(args)
    lc.closing(client.close, "socket")
    keys, screen = _keys_and_screen(lc)
    session = _session(args, cfg.limits, MonotonicClock())
    why = run_remote(lambda req: request(client, req, timeout_s=5.0), session, keys, screen, lc.stop,
                     note=f"driving the service on {client.path}")
    screen.message(f"teleop ended ({why}): the service stopped the robot")
    return 0
