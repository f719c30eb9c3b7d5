"""``robotnav calibrate imu|odometry|lidar``: measure what the config and the IMU need.

    robotnav calibrate imu      --config config/robot.yaml [--out calibration.yaml] [--json est.json]
    robotnav calibrate odometry --config config/robot.yaml --map lab --initial-pose X Y YAW [--radius-m 0.5]
    robotnav calibrate odometry --config config/robot.yaml --measured-distance-m 0.498   # no map
    robotnav calibrate lidar    --config config/robot.yaml --map lab --initial-pose X Y YAW

The robot drives itself, slowly, through the safety layer, within ``--radius-m`` of where it
stands (the IMU tool only rotates in place); anything within that radius (plus the footprint and
the stop margin) at the start is refused. Each tool prints its estimates with their standard
deviation, ``--out`` writes (or updates: one section per tool) the calibration file a config loads
with ``calibration: {file: PATH}``, ``--json`` the estimates with ``_std`` twins. With a config
whose drivers are simulated the world runs on the simulated clock, faster than real time, with the
errors of ``sim.truth``. Bad input is one line and exit 2; a measurement that fails (an obstacle,
a scan match or a fit that does not converge, a safety stop) one line and exit 1; nothing is
written then.
"""

from __future__ import annotations

import argparse
from typing import Any

TOOLS = {
    "imu": "gyro bias, accelerometer offsets (standing still), magnetometer hard/soft iron (rotating in place)",
    "odometry": "wheel radius and rotation lever (lx + ly) from straight runs and spins; slip while strafing",
    "lidar": "the lidar's mount (x, y, yaw) from scan matching against the map while rotating",
}


def add_parser(sub):
    p = sub.add_parser("calibrate", help="calibrate the IMU, the odometry or the lidar mount (drives the robot)")
    kinds = p.add_subparsers(dest="what", metavar="WHAT", required=True)
    for name, help_ in TOOLS.items():
        kp = kinds.add_parser(name, help=help_, description=help_)
        add_arguments(kp, name)
        kp.add_argument("--log-level", default=argparse.SUPPRESS, choices=["debug", "info", "warning", "error"])
    return p


def add_arguments(p: argparse.ArgumentParser, what: str) -> None:
    p.set_defaults(what=what)
    p.add_argument("--config", default="robot", help="robot configuration: a file or a bundled name (default: %(default)s)")
    p.add_argument("--map", metavar="MAP", help="map YAML or a bundled map's name"
                   + (" (required)" if what == "lidar" else " (required unless --measured-distance-m)" if what == "odometry" else ""))
    p.add_argument("--initial-pose", nargs=3, type=float, metavar=("X", "Y", "YAW"), default=None,
                   help="the robot's pose in the map (default 0 0 0)")
    p.add_argument("--radius-m", type=float, default=0.5 if what != "imu" else 0.0,
                   help="the robot moves at most this far from where it stands (default: %(default)s)")
    p.add_argument("--out", metavar="FILE", help="write/update the calibration YAML file")
    p.add_argument("--json", metavar="FILE", help="write the estimates (with _std twins) as JSON")
    p.add_argument("--seed", type=int, default=0, help="simulated drivers only: the noise seed")
    if what == "imu":
        p.add_argument("--still-s", type=float, default=10.0, help="standing still for the gyro bias (default: %(default)s)")
        p.add_argument("--pose-s", type=float, default=3.0, help="standing still at each further heading (default: %(default)s)")
    if what == "odometry":
        p.add_argument("--repeats", type=int, default=2, help="forward/back (and left/right) pairs (default: %(default)s)")
        p.add_argument("--turns", type=int, default=1, help="whole turns each way (default: %(default)s)")
        p.add_argument("--measured-distance-m", type=float, default=None,
                       help="without a map: how far the robot really travelled in its straight run of "
                            "--radius-m by the encoders, as you measured it (asked for after the run if absent)")
    if what == "lidar":
        p.add_argument("--repeats", type=int, default=2, help="forward/back pairs for the yaw (default: %(default)s)")
        p.add_argument("--stops", type=int, default=8, help="stops of the rotation in place (default: %(default)s)")


def run(args) -> int:
    from robotnav.runtime.lifecycle import Lifecycle

    with Lifecycle(f"robotnav calibrate {args.what}", hard_exit_after_s=1.5, exit_on_signal=True) as lc:
        return _run(args, lc)
    return lc.exit_status  # a stop signal ended start-up


def _check_args(args) -> None:
    import math
    import sys

    from robotnav.core.errors import UsageError

    needs_map = args.what == "lidar" or (args.what == "odometry" and args.measured_distance_m is None
                                         and not sys.stdin.isatty())
    if needs_map and not args.map:
        why = ("the mount is measured by scan matching against the map" if args.what == "lidar" else
               "the true travel comes from scan matching against the map, or give --measured-distance-m")
        raise UsageError(f"--map: required for robotnav calibrate {args.what} ({why})")
    if not (math.isfinite(args.radius_m) and 0.0 <= args.radius_m <= 5.0):
        raise UsageError(f"--radius-m: expected a distance from 0 to 5 m, got {args.radius_m:g}")
    if args.what != "imu" and args.radius_m < 0.2:
        raise UsageError(f"--radius-m: expected at least 0.2 m for {args.what} (straight runs), got {args.radius_m:g}")
    if args.what == "imu" and not (1.0 <= args.still_s <= 600 and 0.5 <= args.pose_s <= 600):
        raise UsageError("--still-s, --pose-s: expected 1-600 s and 0.5-600 s")
    for name in ("repeats", "turns", "stops"):
        v = getattr(args, name, None)
        if v is not None and not 1 <= v <= (64 if name == "stops" else 20):
            raise UsageError(f"--{name}: expected a whole number from 1 to {64 if name == 'stops' else 20}, got {v}")
    if args.what == "lidar" and args.stops < 3:
        raise UsageError(f"--stops: expected at least 3, got {args.stops}")
    if args.what == "odometry" and args.measured_distance_m is not None and not (
            math.isfinite(args.measured_distance_m) and args.measured_distance_m > 0):
        raise UsageError(f"--measured-distance-m: expected a distance > 0, got {args.measured_distance_m:g}")


def _run(args, lc) -> int:
    import numpy as np

    from robotnav.calibration import output
    from robotnav.config import load_config
    from robotnav.core import resources
    from robotnav.core.clock import MonotonicClock, SimClock
    from robotnav.core.types import Pose2D
    from robotnav.runtime import calibration_tools as tools
    from robotnav.runtime.calibration_session import Session
    from robotnav.runtime.wiring import build_drivers

    _check_args(args)
    cfg = load_config(resources.resolve("config", args.config, "--config"))
    previous = output.read_existing(args.out) if args.out else None  # a bad file: exit 2 before moving
    initial = Pose2D(*(args.initial_pose or (0.0, 0.0, 0.0)))
    grid, map_path, matcher = None, None, None
    if args.map:
        from robotnav.localization.scanmatch import ScanMatcher
        from robotnav.maps.io import load_map
        from robotnav.planning import inflation_radius_m
        from robotnav.runtime.goal_check import GoalCheck

        map_path = resources.resolve("map", args.map, "--map")
        grid = load_map(map_path, unknown_is_occupied=cfg.map.unknown_is_occupied)
        GoalCheck(grid, inflation_radius_m(cfg)).check_pose((initial.x, initial.y))
        matcher = ScanMatcher(grid, cfg.localization.scan_match)
    backends = {cfg.drivers.lidar.backend, cfg.drivers.imu.backend, cfg.drivers.motors.backend}
    world = None
    clock: Any
    if "sim" in backends:
        from robotnav.sim.realtime import WorldClock
        from robotnav.sim.world import RobotSpec, World

        base = SimClock()
        world = World(grid if grid is not None else tools.empty_room(), RobotSpec.from_config(cfg), initial,
                      params=cfg.sim, rng=np.random.default_rng(args.seed), t0=base.now())
        clock = WorldClock(world, base)
    else:
        clock = MonotonicClock()
    drivers = build_drivers(cfg, clock, world=world, seed=args.seed)
    if args.what == "imu":
        tools.raw_imu(drivers.imu)  # measure the sensor itself, not what an older calibration made of it
    drivers.open_under(lc, drivers.motors.stop)
    lc.running()
    session = Session(cfg, drivers, clock, stop=lc.stop, matcher=matcher)
    session.wait_for_sensors()
    try:
        result = tools.TOOLS[args.what](session, args, initial)
    finally:
        session.stop_motors()
    where = output.measured(args, cfg, map_path, simulated=world is not None)
    print(result.report(cfg))
    if args.out:
        output.write_yaml(args.out, previous, args.what, result.section(where))
        print(f"wrote {args.out}")
    if args.json:
        output.write_json(args.json, result.json(where))
        print(f"wrote {args.json}")
    return 0
