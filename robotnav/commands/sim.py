"""``robotnav sim SCENARIO.yaml``: run the stack against the simulated world and score the run.

``--hil``: hardware in the loop (:mod:`robotnav.hil`): the robot's real backends against the
byte-level emulators the simulated world feeds, on the real clock; then the same scenario on
the ``sim`` backends, and whether the two agree.

Exit status: 0 when the goal was reached with no collision, 1 when the goal was not reached (the
scenario's time limit ran out or the stack gave up) or a collision occurred, 2 for bad input
(one line on stderr). The JSON and the plot are written in every case, so a failed run can be
looked at.
"""

from __future__ import annotations

import dataclasses
import json
import sys

MODES = ("hybrid", "astar", "improved", "dwa")
ANIMATION_FRAMES = 300  # at most: a 150 s run is 3000 cycles, a GIF of them all would not render
EXIT_STATUS_HELP = ("exit status: 0 when the goal was reached with no collision; 1 when the goal was "
                    "not reached (time limit, or the stack gave up) or a collision occurred; 2 for "
                    "bad input (config, scenario, map or option).")


def exit_status(result: dict) -> int:
    """0 for a run that reached the goal with no collision, else 1."""
    return 0 if result["reached"] and result["collisions"] == 0 else 1


def add_parser(sub):
    p = sub.add_parser("sim", help="run a scenario in the simulator and report ground-truth metrics",
                       description="Run a scenario in the simulator with the full stack and report "
                                   "ground-truth metrics.",
                       epilog=EXIT_STATUS_HELP)
    p.add_argument("scenario", help="scenario YAML or a bundled scenario's name (e.g. lab_static)")
    p.add_argument("--config", default=None,
                   help="robot config: a file or a bundled name (default: sim; with --hil: robot, "
                        "whose real backends run against the emulators)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    p.add_argument("--realtime", action="store_true", help="pace simulated time to the wall clock")
    p.add_argument("--json", metavar="OUT", help="write the metrics as JSON")
    p.add_argument("--plot", metavar="OUT.png",
                   help="plot the map, the first plan and the replans, the driven path coloured by "
                        "speed, the estimate, the people's tracks and their closest approach")
    p.add_argument("--animate", metavar="OUT.gif",
                   help=f"write an animation of the run (robot, scan, plan, DWA candidates, people; "
                        f"at most {ANIMATION_FRAMES} frames)")
    p.add_argument("--unknown-pose", action="store_true",
                   help="do not tell the stack where the robot starts: it finds itself on the map first "
                        "(global localisation, turning in place)")
    p.add_argument("--mode", choices=MODES, default=None,
                   help="navigation mode (default: navigation.mode of the config, hybrid)")
    p.add_argument("--hil", action="store_true",
                   help="hardware in the loop: the config's real backends (rplidar, mpu9250, mcu_serial/"
                        "mcu_can) open emulated devices fed by the simulated world; runs in real time")
    p.add_argument("--hil-faults", metavar="FILE", help="with --hil: faults to inject (YAML, see README)")
    p.add_argument("--hil-link", choices=("config", "serial", "can"), default="config",
                   help="with --hil: the motor MCU's link (default: the config's backend; can = mcu_can "
                        "over python-can's in-process virtual bus)")
    p.add_argument("--hil-no-compare", action="store_true",
                   help="with --hil: skip the reference run on the sim backends")
    from robotnav.telemetry.options import add_arguments

    add_arguments(p, blackbox_default="none in the simulator")
    return p


def run(args) -> int:
    from robotnav.config import load_config
    from robotnav.core.errors import UsageError
    from robotnav.core.outputs import PLOT_SUFFIXES, check_output, write_output
    from robotnav.runtime.sim_harness import Mission
    from robotnav.sim.scenario import load_scenario

    if args.seed is not None and not 0 <= args.seed <= 2**32 - 1:
        raise UsageError(f"--seed: expected a whole number from 0 to {2**32 - 1}, got {args.seed}")
    json_out = check_output(args.json, "--json")
    plot_out = check_output(args.plot, "--plot", PLOT_SUFFIXES)
    gif_out = check_output(args.animate, "--animate", (".gif",))
    from robotnav.core import resources

    hil = bool(getattr(args, "hil", False))
    if not hil and (getattr(args, "hil_faults", None) or getattr(args, "hil_link", "config") != "config"
                    or getattr(args, "hil_no_compare", False)):
        raise UsageError("--hil-faults, --hil-link and --hil-no-compare need --hil")
    if hil and args.realtime:
        raise UsageError("--realtime: --hil always runs in real time")
    config_name = args.config or ("robot" if hil else "sim")
    cfg = load_config(resources.resolve("config", config_name, "--config"))
    scenario = load_scenario(resources.resolve("scenario", args.scenario, "scenario"), cfg.geometry.footprint_radius_m,
                             unknown_is_occupied=cfg.map.unknown_is_occupied)
    from robotnav.runtime.wiring import build_sim_stack, build_sim_stack_unknown_pose

    factory = build_sim_stack_unknown_pose if args.unknown_pose else build_sim_stack
    mode = args.mode or cfg.navigation.mode
    if hil:
        return _run_hil(args, cfg, scenario, mode, json_out, plot_out)
    mission = Mission(cfg, scenario, seed=args.seed, realtime=args.realtime,
                      frames=ANIMATION_FRAMES if gif_out is not None else 0)
    from robotnav.telemetry.options import options_from_args

    topts = dataclasses.replace(options_from_args(args, blackbox_dir=None), lossless=not args.realtime)
    telemetry = None
    if topts.active:
        from robotnav.telemetry.simrun import sim_telemetry

        factory, telemetry = sim_telemetry(topts, mission, scenario, mode)
    tty = sys.stdout.isatty()

    def progress(m) -> None:
        print(f"\r  t {m.clock.now():7.2f} s   to goal {m.distance_to_goal():6.2f} m   "
              f"speed {m.speed_mps():4.2f} m/s ", end="", flush=True)

    try:
        result = mission.run(factory, mode=mode, progress=progress if tty else None)
    finally:
        if telemetry is not None:
            telemetry.close()
    if telemetry is not None:
        result["telemetry"] = telemetry.stats()
    if tty:
        print()
    summary = (f"{scenario.name} (seed {result['seed']}, {mode}): "
               f"{'reached' if result['reached'] else 'NOT reached'} in {result['time_s']:.2f} s, "
               f"path {result['path_length_m']:.2f} m, collisions {result['collisions']}, "
               f"min clearance {result['min_clearance_m']:.3f} m, end error "
               f"{result['end_error_m']:.3f} m, wall {result['wall_s']:.2f} s "
               f"({result['time_s'] / max(result['wall_s'], 1e-9):.0f}x real time)")
    print(summary)
    for f in (telemetry.stats()["record_files"] if telemetry is not None else []):
        print(f"wrote {f}")
    if json_out is not None:
        print(f"wrote {write_output(json_out, json.dumps(result, indent=2) + chr(10), '--json')}")
    if plot_out is not None or gif_out is not None:
        from robotnav.report.trace import trace_from_mission

        trace = trace_from_mission(mission, result)
    if plot_out is not None:
        from robotnav.report.plot import plot_trace

        plot_trace(trace, plot_out, option="--plot")
        print(f"wrote {plot_out}")
    if gif_out is not None:
        from robotnav.report.animate import animate_trace

        radii = [o.radius_m if o.shape == "circle" else max(o.half_x_m, o.half_y_m)
                 for o in scenario.obstacles]  # in the order of trace.people
        anim = animate_trace(trace, gif_out, footprint_radius_m=cfg.geometry.footprint_radius_m,
                             person_radius_m=radii, option="--animate")
        print(f"wrote {gif_out} ({anim.frames} frames)")
    return exit_status(result)


def _run_hil(args, cfg, scenario, mode, json_out, plot_out) -> int:
    from robotnav.core.errors import ConfigError
    from robotnav.core.outputs import write_output
    from robotnav.hil.compare import agreement
    from robotnav.hil.config import check_real_backends, sim_twin_config
    from robotnav.hil.faults import FaultPlan, load_faults, stopping_ok
    from robotnav.hil.mission import ROTATION_HZ, HilMission
    from robotnav.runtime.sim_harness import Mission
    from robotnav.runtime.wiring import build_sim_stack

    check_real_backends(cfg)
    plan = load_faults(args.hil_faults) if args.hil_faults else FaultPlan()
    plan.check_within(scenario.time_limit_s)
    mission = HilMission(cfg, scenario, seed=args.seed, faults=plan, link=args.hil_link)
    serial_only = plan.needs_serial()
    if serial_only is not None and mission.motors_backend != "mcu_serial":
        raise ConfigError(plan.source, f"faults[{serial_only}].kind",
                          "a fault a CAN link can have (mcu_corrupt flips bytes on a serial link only)",
                          "mcu_corrupt")
    tty = sys.stdout.isatty()

    def progress(m) -> None:
        print(f"\r  t {m.clock.now() - m.t_start:7.2f} s   to goal {m.distance_to_goal():6.2f} m   "
              f"speed {m.speed_mps():4.2f} m/s ", end="", flush=True)

    result = mission.run(build_sim_stack, mode=mode, progress=progress if tty else None)
    if tty:
        print()
    h = result["hil"]
    print(f"{scenario.name} (seed {result['seed']}, {mode}, hil: {h['backends']['lidar']} "
          f"{h['lidar_scan_mode']}, {h['backends']['imu']}, {h['backends']['motors']} over {h['motors_link']}): "
          f"{'reached' if result['reached'] else 'NOT reached'} in {result['time_s']:.2f} s, "
          f"collisions {result['collisions']}, end error {result['end_error_m']:.3f} m, "
          f"localisation RMSE {result.get('loc_rmse_m', float('nan')):.3f} m")
    c = h["driver_counters"]
    print(f"  drivers: lidar {c['lidar'].get('bytes_read', 0)} bytes, {c['lidar'].get('scans', 0)} scans, "
          f"{c['lidar'].get('resyncs', 0)} resyncs; motors {c['motors'].get('bytes_read', 0)} bytes, "
          f"{c['motors'].get('frames', 0)} frames, {c['motors'].get('crc_errors', 0)} CRC errors, "
          f"{c['motors'].get('reconnects', 0)} reconnects; imu {c['imu'].get('samples', 0)} samples, "
          f"{c['imu'].get('i2c_errors', 0)} I2C errors")
    for f in h["faults"]:
        print(f"  fault {f['kind']} at {f['at_s']:g} s: noticed {_t(f['noticed_at_s'])}, stopped "
              f"{_t(f['stopped_at_s'])}, resumed {_t(f['resumed_at_s'])}")
    if plan.faults:
        h["stopping_ok"] = stopping_ok(h["faults"])
    if not args.hil_no_compare:
        twin = sim_twin_config(cfg, beams=mission.beams_per_revolution, rotation_hz=ROTATION_HZ)
        ref = Mission(twin, scenario, seed=args.seed).run(build_sim_stack, mode=mode)
        h["agreement"] = agree = agreement(result, ref, rate_hz=cfg.loop.rate_hz)
        s = agree["sim"]
        print(f"  sim backends: {'reached' if s['reached'] else 'NOT reached'} in {s['time_s']:.2f} s, "
              f"end error {s['end_error_m']:.3f} m, localisation RMSE {s.get('loc_rmse_m') or float('nan'):.3f} m: "
              f"{'agree' if agree['agrees'] else 'DISAGREE'} (tolerances: end error "
              f"{agree['tolerances']['end_error_m']:g} m, localisation RMSE +{agree['tolerances']['loc_rmse_m']:g} m)")
        for why in agree["not_checked"].values():
            print(f"  not compared: localisation ({why})")
    if json_out is not None:
        print(f"wrote {write_output(json_out, json.dumps(result, indent=2) + chr(10), '--json')}")
    if plot_out is not None:
        from robotnav.report.plot import plot_trace
        from robotnav.report.trace import trace_from_mission

        plot_trace(trace_from_mission(mission, result), plot_out, option="--plot")
        print(f"wrote {plot_out}")
    return exit_status(result)


def _t(v) -> str:
    return "never" if v is None else f"{v:.2f} s"
