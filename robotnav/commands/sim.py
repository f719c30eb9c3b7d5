"""``robotnav sim SCENARIO.yaml``: run the stack against the simulated world and score the run."""

from __future__ import annotations

import dataclasses
import json
import sys

MODES = ("hybrid", "astar", "improved", "dwa")
ANIMATION_FRAMES = 300  # at most: a 150 s run is 3000 cycles, a GIF of them all would not render


def add_parser(sub):
    p = sub.add_parser("sim", help="run a scenario in the simulator and report ground-truth metrics")
    p.add_argument("scenario", help="scenario YAML or a bundled scenario's name (e.g. lab_static)")
    p.add_argument("--config", default="sim", help="robot config with sim backends: a file or a bundled name (default: %(default)s)")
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

    cfg = load_config(resources.resolve("config", args.config, "--config"))
    scenario = load_scenario(resources.resolve("scenario", args.scenario, "scenario"), cfg.geometry.footprint_radius_m,
                             unknown_is_occupied=cfg.map.unknown_is_occupied)
    from robotnav.runtime.wiring import build_sim_stack, build_sim_stack_unknown_pose

    factory = build_sim_stack_unknown_pose if args.unknown_pose else build_sim_stack
    mode = args.mode or cfg.navigation.mode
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
    return 0
