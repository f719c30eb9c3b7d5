"""``robotnav map``: build a map_server map from the robot's own lidar, odometry and gyro.

    robotnav map --config config/sim.yaml --world config/maps/lab.yaml \\
                 --mission config/missions/lab_map_loop.yaml --out out/lab_built [--json OUT]

The robot follows the waypoints of ``--mission`` with the local planner on the map built so far
(:mod:`robotnav.runtime.mapping_stack`). With the simulated drivers, ``--world`` is the simulated
world's truth, never shown to the mapper; the figures of agreement with it are reported. The
map's frame is the frame of ``--initial-pose`` (default: the mission's). The map is written only
when the mission completes; otherwise what was built goes to ``NAME.partial.yaml`` and the
command exits 1. Driving by teleop and building from a recording (``--from``) are not available yet.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import pathlib
import sys
import tempfile

from robotnav.core.errors import RobotnavError

log = logging.getLogger("robotnav.map")

PROGRESS_EVERY_S = 5.0


class MappingFailed(RobotnavError):
    """Mapping produced nothing worth saving (no lidar data, no keyframe)."""

    exit_status = 1


def add_parser(sub):
    p = sub.add_parser("map", help="build a map from the robot's lidar while it drives a mission")
    p.add_argument("--config", default=None,
                   help="robot configuration (default: config/sim.yaml; with --from, the recording's own)")
    p.add_argument("--out", required=True, metavar="NAME", help="output map: NAME.yaml + NAME.pgm")
    p.add_argument("--initial-pose", nargs=3, type=float, metavar=("X", "Y", "YAW"),
                   help="pose of the start in the map's frame (default: the mission's, else 0 0 0)")
    p.add_argument("--mission", metavar="FILE", help="mission YAML whose waypoints the robot drives")
    p.add_argument("--teleop", action="store_true",
                   help="drive the robot by keyboard while it maps (robotnav teleop's keys, deadman and "
                        "safety layer); Ctrl-C ends the drive and saves the map")
    p.add_argument("--from", dest="from_mcap", metavar="FILE.mcap",
                   help="build the map offline from a recording (robotnav run/serve/teleop --record): its "
                        "scans, wheel states and IMU samples, on the recorded clock")
    p.add_argument("--world", metavar="MAP", help="simulated world (truth; sim drivers only)")
    p.add_argument("--json", metavar="OUT", help="write the figures as JSON")
    p.add_argument("--seed", type=int, default=0, help="simulator seed (default: %(default)s)")
    p.add_argument("--time-limit", type=float, default=600.0, metavar="S",
                   help="give up after this long (simulated or real seconds; default %(default)s)")
    p.add_argument("--resolution", type=float, default=None, metavar="M", help="cell size (default 0.05)")
    p.add_argument("--size", type=float, default=None, metavar="M",
                   help="side of the square area allocated around the start (default 24)")
    p.add_argument("--max-cycles", type=int, default=None, help=argparse.SUPPRESS)  # tests
    return p


def _out_paths(name: str) -> tuple[pathlib.Path, pathlib.Path]:
    base = pathlib.Path(name)
    if base.suffix in (".yaml", ".yml", ".pgm"):
        base = base.with_suffix("")
    return base.with_name(base.name + ".yaml"), base.with_name(base.name + ".partial.yaml")


def _check_writable(path: pathlib.Path) -> None:
    from robotnav.core.errors import UsageError

    d = path.parent if str(path.parent) else pathlib.Path(".")
    if not d.is_dir():
        raise UsageError(f"--out: cannot write {path}: no such directory {d}")
    try:
        with tempfile.NamedTemporaryFile(dir=d, prefix=".robotnav-map-", delete=True):
            pass
    except OSError as e:
        raise UsageError(f"--out: cannot write {path}: {e.strerror or type(e).__name__}") from None


def save_atomically(grid, yaml_path: pathlib.Path) -> None:
    """Write the map beside its final place, then move the image and the YAML into it: a crash
    never leaves a half-written map under the final name."""
    from robotnav.maps.io import save_map

    with tempfile.TemporaryDirectory(dir=yaml_path.parent, prefix=".robotnav-map-") as tmp:
        tmp_yaml = pathlib.Path(tmp) / yaml_path.name
        save_map(grid, tmp_yaml)
        os.replace(tmp_yaml.with_suffix(".pgm"), yaml_path.with_suffix(".pgm"))
        os.replace(tmp_yaml, yaml_path)


def run(args) -> int:
    from robotnav.config import load_config
    from robotnav.core.errors import UsageError
    from robotnav.core.types import Pose2D
    from robotnav.runtime.mission_file import load_mission
    from robotnav.runtime.stack import MissionPlan, goals_from

    out_yaml, partial_yaml = _out_paths(args.out)
    if args.from_mcap:
        if args.mission or args.world:
            raise UsageError("--from: a recording is mapped as it was driven (no --mission, no --world)")
        _check_writable(out_yaml)
        return _run_recording(args, out_yaml, partial_yaml)
    cfg = load_config(args.config or "config/sim.yaml")
    _check_writable(out_yaml)
    if args.teleop and args.mission:
        raise UsageError("--teleop: the robot is driven by hand or by a mission, not both")
    if not args.mission and not args.teleop:
        raise UsageError("--mission: required (or --teleop to drive by hand, or --from FILE.mcap)")
    if args.time_limit <= 0 or not math.isfinite(args.time_limit):
        raise UsageError(f"--time-limit: expected a number > 0, got {args.time_limit}")
    mf = load_mission(args.mission) if args.mission else None
    init = Pose2D(*(args.initial_pose or (mf.initial_pose if mf is not None else None) or (0.0, 0.0, 0.0)))
    params = _mapping_params(args)
    if mf is None:
        return _run_teleop(args, cfg, init, params, out_yaml, partial_yaml)
    plan = MissionPlan(goals_from(mf.waypoints), False)
    backends = {cfg.drivers.lidar.backend, cfg.drivers.imu.backend, cfg.drivers.motors.backend}
    if backends == {"sim"}:
        if not args.world:
            raise UsageError("--world: required with simulated drivers (the world to map)")
        stack, result, truth = _run_sim(cfg, args, init, plan, params)
    else:
        if args.world:
            raise UsageError("--world: only with simulated drivers (config drivers are not all sim)")
        stack, result, truth = _run_robot(cfg, args, init, plan, params), {}, None
    return _finish(args, stack, result, truth, out_yaml, partial_yaml)


def _progress_line(t: float, stack) -> str:
    s = stack.mapper.stats()
    p = stack.pose
    return (f"  t {t:7.1f} s  area {s.area_m2:6.1f} m2  keyframes {s.keyframes:4d}  loop closures "
            f"{s.loop_closures}  pose ({p.x:.2f}, {p.y:.2f}, {p.yaw:.2f})")


def _run_sim(cfg, args, init, plan, params):
    from robotnav.maps.io import load_map
    from robotnav.runtime.mapping_stack import build_mapping_stack
    from robotnav.runtime.sim_harness import Mission
    from robotnav.sim.scenario import Scenario

    if args.seed < 0:
        from robotnav.core.errors import UsageError
        raise UsageError(f"--seed: expected a whole number >= 0, got {args.seed}")
    truth = load_map(args.world, unknown_is_occupied=cfg.map.unknown_is_occupied)
    last = plan.goals[-1]
    scenario = Scenario(name=f"map {pathlib.Path(args.world).stem}", source=str(args.world),
                        map_path=pathlib.Path(args.world), map=truth, start=init,
                        goal_xy=(last.x, last.y), goal_yaw=last.yaw, time_limit_s=args.time_limit,
                        seed=args.seed, static_additions=(), obstacles=())
    mission = Mission(cfg, scenario, seed=args.seed)

    def factory(ctx):  # ctx.map is the world's truth: not handed to the mapper
        return build_mapping_stack(ctx.config, ctx, initial_pose=init, t0=ctx.clock.now(), mission=plan,
                                   params=params, deterministic=True)

    next_t = [0.0]

    def progress(m) -> None:
        t = m.clock.now()
        if t >= next_t[0] and m.stack is not None:
            print(_progress_line(t, m.stack), flush=True)
            next_t[0] = t + PROGRESS_EVERY_S

    result = mission.run(factory, progress=progress)
    result["true_end_pose"] = [round(v, 4) for v in (mission.world.pose.x, mission.world.pose.y, mission.world.pose.yaw)]
    return mission.stack, result, (truth, mission.world.pose)


def _run_robot(cfg, args, init, plan, params):
    import signal

    from robotnav.core.clock import MonotonicClock
    from robotnav.runtime.loop import ControlLoop
    from robotnav.runtime.mapping_stack import build_mapping_stack
    from robotnav.runtime.wiring import build_drivers

    clock = MonotonicClock()
    drivers = build_drivers(cfg, clock, seed=0)
    stack = build_mapping_stack(cfg, drivers, initial_pose=init, t0=clock.now(), mission=plan,
                                params=params, deterministic=False)
    try:
        drivers.open_all()
    except BaseException:
        stack.close()
        raise
    t0 = clock.now()

    class Body:
        next_t = t0

        def cycle(self, now, stages):
            keep = stack.cycle(now, stages)
            if now >= self.next_t:
                print(_progress_line(now - t0, stack), flush=True)
                self.next_t = now + PROGRESS_EVERY_S
            return keep and now - t0 < args.time_limit

    loop_ = ControlLoop(clock, Body(), cfg.loop.rate_hz)

    def on_signal(signum, _frame):
        log.info("%s: stopping", signal.Signals(signum).name)
        stack.stop_motors()
        loop_.request_stop()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        loop_.run(max_cycles=args.max_cycles)
    finally:
        stack.stop_motors()
        stack.close()
        drivers.close_all()
        for s, h in old.items():
            signal.signal(s, h)
    return stack


def _mapping_params(args):
    """The mapper's parameters with ``--resolution`` / ``--size`` applied (each a number > 0)."""
    from robotnav.core.errors import UsageError
    from robotnav.mapping import MappingParams

    overrides = {k: v for k, v in (("resolution_m", args.resolution), ("size_m", args.size)) if v is not None}
    for k, v in overrides.items():
        if not (v > 0 and math.isfinite(v)):
            raise UsageError(f"--{k.split('_')[0]}: expected a number > 0, got {v}")
    return MappingParams(**overrides)


def _run_teleop(args, cfg, init, params, out_yaml: pathlib.Path, partial_yaml: pathlib.Path) -> int:
    """``--teleop``: the mapping stack, passive, driven by robotnav teleop's keys through its safety
    layer; the map is complete when the drive ends with the quit key."""
    import types

    from robotnav.commands.teleop import HARD_EXIT_AFTER_S, _keys_and_screen, _session
    from robotnav.core.clock import MonotonicClock
    from robotnav.core.errors import UsageError
    from robotnav.runtime.lifecycle import Lifecycle
    from robotnav.runtime.loop import ControlLoop
    from robotnav.runtime.mapping_stack import build_mapping_stack
    from robotnav.runtime.stack import MissionPlan
    from robotnav.runtime.wiring import build_drivers
    from robotnav.teleop.local import TeleopBody

    simulated = "sim" in {cfg.drivers.lidar.backend, cfg.drivers.imu.backend, cfg.drivers.motors.backend}
    if simulated and not args.world:
        raise UsageError("--world: required with simulated drivers (the world to map)")
    if not simulated and args.world:
        raise UsageError("--world: only with simulated drivers (config drivers are not all sim)")
    with Lifecycle("robotnav map --teleop", hard_exit_after_s=HARD_EXIT_AFTER_S) as lc:
        if simulated:
            from robotnav.maps.io import load_map
            from robotnav.sim.realtime import realtime_world_clock

            true_map = load_map(args.world, unknown_is_occupied=cfg.map.unknown_is_occupied)
            clock, world = realtime_world_clock(cfg, true_map, init)
        else:
            clock, world = MonotonicClock(), None
        drivers = build_drivers(cfg, clock, world=world, seed=args.seed)
        stack = build_mapping_stack(cfg, drivers, initial_pose=init, t0=clock.now(), mission=MissionPlan(()),
                                    params=params, deterministic=False, passive=True)
        closed: list[bool] = []

        def close_stack() -> None:  # once: on the way out, or before saving
            if not closed:
                closed.append(True)
                stack.close()
        lc.closing(close_stack, "mapper")
        drivers.open_under(lc, stack.stop_motors)
        keys, screen = _keys_and_screen(lc)
        speeds = types.SimpleNamespace(speed=0.2, turn=0.8, deadman=0.5)  # robotnav teleop's defaults
        body = TeleopBody(stack, _session(speeds, cfg.limits, clock), keys, screen)
        loop = ControlLoop(clock, body, cfg.loop.rate_hz, stop=lc.stop)
        lc.running()
        if world is not None:
            clock.base.resync()  # real time from the first cycle
        loop.run(max_cycles=args.max_cycles)
        stack.manual_twist = None
        stack.stop_motors()
        close_stack()  # a loop closure still on the worker is in the map
        # the drive ends when the driver says so (Ctrl-C, Ctrl-D, a stop signal): that map is whole;
        # the end of the input (the terminal went away) leaves it partial
        ended = lc.signal_name or body.quit_reason or "cycle limit"
        stack.outcome = "stopped: end of input" if body.quit_reason == "end of input" else "reached"
        log.info("map --teleop: the drive ended (%s)", ended)
        truth = (true_map, world.pose) if world is not None else None
        return _finish(args, stack, {}, truth, out_yaml, partial_yaml)
    return lc.exit_status


def _run_recording(args, out_yaml: pathlib.Path, partial_yaml: pathlib.Path) -> int:
    """``--from FILE.mcap``: the recorded sensor data through the mapper, cycle by cycle at the
    recorded times (the replay drivers of :mod:`robotnav.telemetry.replay`); the map is complete
    when the whole recording was read."""
    import itertools
    import time

    from robotnav.core.errors import UsageError
    from robotnav.core.types import Pose2D
    from robotnav.runtime.loop import Stages
    from robotnav.runtime.mapping_stack import build_mapping_stack
    from robotnav.runtime.stack import MissionPlan
    from robotnav.runtime.wiring import Drivers
    from robotnav.telemetry.replay import (
        ReplayFeed,
        ReplayImu,
        ReplayLidar,
        ReplayMotors,
        load_replay_config,
        read_recording,
    )

    src = pathlib.Path(args.from_mcap)
    if not src.is_file():
        raise UsageError(f"--from: {src}: no such recording")
    meta, cycles = read_recording(src)
    cfg = load_replay_config(meta, args.config)
    init = Pose2D(*(args.initial_pose or meta.get("initial_pose") or (0.0, 0.0, 0.0)))
    params = _mapping_params(args)
    feed = ReplayFeed()
    drivers = Drivers(ReplayLidar(feed), ReplayImu(feed), ReplayMotors(feed))  # type: ignore[arg-type]
    it = iter(cycles)
    first = next(it, None)
    if first is None:
        raise MappingFailed(f"--from: {src}: no recorded cycles, nothing mapped")
    t0 = float(first["t"])
    stack = build_mapping_stack(cfg, drivers, initial_pose=init, t0=t0, mission=MissionPlan(()),
                                params=params, deterministic=True, passive=True)
    stages = Stages(time.perf_counter, history=4096)
    next_t = t0
    cycles_read = 0
    try:
        for rec in itertools.chain([first], it):
            t = float(rec["t"])
            feed.load(rec)
            stack.cycle(t, stages)
            cycles_read += 1
            if t >= next_t:
                print(_progress_line(t - t0, stack), flush=True)
                next_t = t + PROGRESS_EVERY_S
            if args.max_cycles is not None and cycles_read >= args.max_cycles:
                break
    finally:
        stack.close()
    complete = args.max_cycles is None or cycles_read < args.max_cycles
    stack.outcome = "reached" if complete else "stopped before the end of the recording"
    return _finish(args, stack, {"recording": str(src), "cycles": cycles_read}, None, out_yaml, partial_yaml)


def _finish(args, stack, result, truth, out_yaml, partial_yaml) -> int:
    stats = stack.mapper.stats()
    if stack.scans_used == 0:
        raise MappingFailed("no lidar data: not one scan arrived, nothing mapped (check drivers.lidar)")
    if stats.keyframes == 0:
        raise MappingFailed("no keyframe: the lidar's scans had no usable beam, nothing mapped")
    complete = stack.outcome == "reached"
    target = out_yaml if complete else partial_yaml
    grid = stack.mapper.occupancy_grid(name=out_yaml.stem)
    save_atomically(grid, target)
    report = {"complete": complete, "outcome": stack.outcome or "stopped", "map": str(target),
              **stats.as_dict(), "map_cells": list(grid.shape),
              "reject_reasons": dict(stack.mapper.reject_reasons)}
    if truth is not None:
        from robotnav.mapping.metrics import compare_maps

        true_map, true_end = truth
        report["truth"] = compare_maps(grid, true_map)
        e = stack.pose
        report["end_error_m"] = round(math.hypot(e.x - true_end.x, e.y - true_end.y), 4)
        report["end_yaw_error_rad"] = round(abs(math.remainder(e.yaw - true_end.yaw, 2 * math.pi)), 4)
        for k in ("time_s", "collisions", "min_clearance_m", "wall_s", "control_cycles", "stage_ms"):
            if k in result:
                report[k] = result[k]
    line = (f"{'mapped' if complete else 'INCOMPLETE'}: {report['area_m2']:.1f} m2, {stats.keyframes} "
            f"keyframes, {stats.loop_closures} loop closures, end pose ({stats.pose.x:.2f}, {stats.pose.y:.2f}, "
            f"{stats.pose.yaw:.2f})")
    if "truth" in report:
        t = report["truth"]
        line += (f"; vs truth: {100 * t['agreement']:.1f} % of observed cells agree, walls within one cell "
                 f"{100 * t['walls_within_one_cell']:.1f} %, end error {100 * report['end_error_m']:.1f} cm")
    print(line)
    if args.json:
        out = pathlib.Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=2) + "\n")
        print(f"wrote {out}")
    if not complete:
        print(f"robotnav: mission not completed ({report['outcome']}): the partial map is {target}, "
              f"not {out_yaml}", file=sys.stderr)
        return 1
    print(f"wrote {target}")
    return 0
