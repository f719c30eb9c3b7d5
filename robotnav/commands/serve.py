"""``robotnav serve``: the robot as a service, idle until told where to go over a local socket.

    robotnav serve --config robot [--map MAP] [--initial-pose X Y YAW] [--socket PATH]

Opens the drivers, loads the map (``--map``, else the config's ``map.file``) and waits idle
(motors stopped, localisation running) for requests from ``robotnav goto / mission / cancel /
pose / status / estop / resume`` (protocol: README, "The service"). The initial pose is
``--initial-pose`` (with simulated drivers also where the simulated robot starts), else the pose
saved on the last clean stop, else unknown (goals are refused until ``robotnav pose``).
The whole command runs inside one :class:`robotnav.runtime.lifecycle.Lifecycle`, as ``robotnav
run`` does: SIGINT, SIGTERM, SIGHUP and SIGQUIT, also during start-up, stop the motors first, then
close the socket, the drivers in reverse order and the planner, and exit 0 within
:data:`HARD_EXIT_AFTER_S`. Under systemd (``Type=notify``) it reports READY, WATCHDOG, STATUS and
STOPPING.
"""

from __future__ import annotations

import argparse
import logging
import os
import pathlib

log = logging.getLogger("robotnav.serve")

TIMINGS_KEPT = 1200  # cycles of timing kept for the status's p50 / p99 (a minute at 20 Hz)
HARD_EXIT_AFTER_S = 1.5  # as robotnav run: the unit's TimeoutStopSec is 5 s


def add_parser(sub):
    p = sub.add_parser("serve", help="run the robot as a service: goals and status over a local socket")
    p.add_argument("--config", default="robot",
                   help="robot configuration: a file or a bundled name (robot, sim; default: %(default)s)")
    p.add_argument("--map", metavar="MAP", help="map_server YAML or a bundled map's name (default: the config's map.file)")
    p.add_argument("--initial-pose", nargs=3, type=float, metavar=("X", "Y", "YAW"),
                   help="initial pose (default: the pose saved on the last clean stop, else unknown)")
    p.add_argument("--socket", metavar="PATH",
                   help="Unix socket (default: $RUNTIME_DIRECTORY, $XDG_RUNTIME_DIR or /tmp/robotnav-$UID, /robotnav.sock)")
    p.add_argument("--state-dir", metavar="DIR",
                   help="where the last pose is kept (default: $STATE_DIRECTORY, else ~/.local/state/robotnav)")
    p.add_argument("--max-cycles", type=int, default=None, help=argparse.SUPPRESS)  # tests
    from robotnav.telemetry.options import add_arguments

    add_arguments(p, blackbox_default="STATE_DIR/blackbox")
    return p


def _state_dir(arg: str | None) -> pathlib.Path | None:
    if arg:
        return pathlib.Path(arg)
    if os.environ.get("STATE_DIRECTORY"):
        return pathlib.Path(os.environ["STATE_DIRECTORY"].split(":")[0])
    base = os.environ.get("XDG_STATE_HOME") or (os.path.expanduser("~/.local/state") if os.environ.get("HOME") else "")
    return pathlib.Path(base) / "robotnav" if base else None


def _map_path(args, cfg) -> pathlib.Path:
    from robotnav.core import resources
    from robotnav.core.errors import UsageError

    if args.map:
        return resources.resolve("map", args.map, "--map")
    if not cfg.map.file:
        raise UsageError(f"--map: required ({cfg.source} has no map.file)")
    if resources.is_bare_name(cfg.map.file):
        return resources.resolve("map", cfg.map.file, f"{cfg.source}: map.file")
    p = pathlib.Path(cfg.map.file)
    return p if p.is_absolute() else pathlib.Path(cfg.source).resolve().parent / p


def run(args) -> int:
    from robotnav.runtime.lifecycle import Lifecycle

    with Lifecycle("robotnav serve", hard_exit_after_s=HARD_EXIT_AFTER_S, exit_on_signal=True) as lc:
        return _serve(args, lc)
    return lc.exit_status  # a stop signal ended start-up


def _serve(args, lc) -> int:
    from robotnav.config import load_config
    from robotnav.core import resources
    from robotnav.core.clock import MonotonicClock
    from robotnav.core.errors import UsageError
    from robotnav.core.types import Pose2D
    from robotnav.maps.io import load_map
    from robotnav.planning import inflation_radius_m
    from robotnav.runtime.goal_check import GoalCheck
    from robotnav.runtime.notify import Notifier
    from robotnav.runtime.protocol import default_socket_path
    from robotnav.runtime.service import Service, StatePaths, service_summary_for_log
    from robotnav.runtime.socket_server import RequestServer
    from robotnav.runtime.stack import MissionPlan
    from robotnav.runtime.wiring import build_drivers, build_stack, start_global_localisation

    cfg = load_config(resources.resolve("config", args.config, "--config"))
    map_path = _map_path(args, cfg)
    grid = load_map(map_path, unknown_is_occupied=cfg.map.unknown_is_occupied)
    map_key = str(map_path.resolve())
    state = StatePaths(_state_dir(args.state_dir))
    goal_check = GoalCheck(grid, inflation_radius_m(cfg))
    if args.initial_pose is not None:
        initial, pose_known = Pose2D(*args.initial_pose), True
        goal_check.check_pose((initial.x, initial.y))
    else:
        saved = state.load_pose(map_key)
        initial, pose_known = (saved, True) if saved is not None else (Pose2D(0.0, 0.0, 0.0), False)
        if saved is not None:
            log.info("initial pose from %s: (%.2f, %.2f, %.2f)", state.pose_file, saved.x, saved.y, saved.yaw)

    simulated = "sim" in {cfg.drivers.lidar.backend, cfg.drivers.imu.backend, cfg.drivers.motors.backend}
    if simulated:
        if not pose_known:
            raise UsageError("--initial-pose: required with simulated drivers (where the simulated robot starts)")
        from robotnav.sim.realtime import realtime_world_clock

        clock, world = realtime_world_clock(cfg, grid, initial)
    else:
        clock, world = MonotonicClock(), None
    if not pose_known and not cfg.localization.global_localization.start_when_unknown:
        log.warning("the robot's pose is unknown: goals are refused until `robotnav pose X Y YAW` "
                    "or `robotnav pose --global`")

    notifier = Notifier.from_environ()
    lc.closing(notifier.close, "notifier")
    from robotnav.telemetry import session as telemetry
    from robotnav.telemetry.options import options_from_args

    topts = options_from_args(args, blackbox_dir=telemetry.default_blackbox_dir(state.state_dir))
    drivers, tap = telemetry.tap_if_active(topts, build_drivers(cfg, clock, world=world, seed=0))
    # the stack first: its planner process is forked before any driver or socket thread exists
    t0 = clock.now()
    stack = build_stack(cfg, grid, drivers, initial_pose=initial, t0=t0, mission=MissionPlan(()),
                        deterministic=False)
    lc.closing(stack.navigator.close, "planner")  # closed last
    body, tel = telemetry.attach(topts, tap, stack, lc, cfg=cfg, grid=grid, now=clock.now, initial_pose=initial,
                                 t0=t0, mission=stack.mission, mode=None, command="serve")

    def stop_motors() -> None:
        stack.stop_motors()
        notifier.stopping("stopping: motors stopped")

    drivers.open_under(lc, stop_motors)
    body.cancel()  # idle: no mission until a goal arrives

    def localise(now: float) -> None:
        start_global_localisation(stack, cfg, grid, now, threaded=True)

    lc.closing(stack.close_global_localisation, "global localisation")
    service = Service(stack=body, clock=clock, rate_hz=cfg.loop.rate_hz, goal_check=goal_check,
                      notifier=notifier, map_path=map_key, pose_known=pose_known, timings_kept=TIMINGS_KEPT,
                      stop=lc.stop, localise=localise)
    if tel is not None:
        tel.loop = service.loop
    if not pose_known and cfg.localization.global_localization.start_when_unknown:
        log.info("the pose is unknown: finding it on the map (global localisation, turning in place)")
        localise(clock.now())
    server = RequestServer(pathlib.Path(args.socket) if args.socket else default_socket_path(), service.submit,
                           service.book)

    def save_pose() -> None:  # closed before the drivers, while the estimate is still live
        pose = service.final_pose(clock.now())
        if pose is not None:
            state.save_pose(pose, map_key)

    lc.closing(save_pose, "pose")
    lc.closing(service.fail_pending, "pending requests")
    lc.closing(server.close, "socket")  # closed first: no request arrives while stopping
    lc.closing(service.fail_pending, "pending requests")
    server.start()
    lc.running()
    if simulated:
        clock.base.resync()  # real time from the first cycle: no race through the start-up's seconds
    service.loop.run(max_cycles=args.max_cycles)
    stack.stop_motors()
    notifier.stopping("stopping: motors stopped")
    log.info("serve ended: %s", service_summary_for_log(service.status(clock.now())))
    return 0
