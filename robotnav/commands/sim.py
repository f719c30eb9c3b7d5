"""``robotnav sim SCENARIO.yaml``: run the stack against the simulated world and score the run.

Exit status: 0 when the goal was reached with no collision, 1 when the goal was not reached (the
scenario's time limit ran out or the stack gave up) or a collision occurred, 2 for bad input
(one line on stderr). The JSON and the plot are written in every case, so a failed run can be
looked at.
"""

from __future__ import annotations

import json
import sys

MODES = ("hybrid", "astar", "improved", "dwa")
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
    p.add_argument("--config", default="sim", help="robot config with sim backends: a file or a bundled name (default: %(default)s)")
    p.add_argument("--seed", type=int, default=None, help="override the scenario's seed")
    p.add_argument("--realtime", action="store_true", help="pace simulated time to the wall clock")
    p.add_argument("--json", metavar="OUT", help="write the metrics as JSON")
    p.add_argument("--plot", metavar="OUT.png", help="plot map, obstacle tracks, path, trajectory")
    p.add_argument("--mode", choices=MODES, default=None,
                   help="navigation mode (default: navigation.mode of the config, hybrid)")
    return p


def run(args) -> int:
    from robotnav.config import load_config
    from robotnav.core.errors import UsageError
    from robotnav.core.outputs import PLOT_SUFFIXES, check_output, write_output, writing
    from robotnav.runtime.sim_harness import Mission
    from robotnav.sim.scenario import load_scenario

    if args.seed is not None and not 0 <= args.seed <= 2**32 - 1:
        raise UsageError(f"--seed: expected a whole number from 0 to {2**32 - 1}, got {args.seed}")
    json_out = check_output(args.json, "--json")
    plot_out = check_output(args.plot, "--plot", PLOT_SUFFIXES)
    from robotnav.core import resources

    cfg = load_config(resources.resolve("config", args.config, "--config"))
    scenario = load_scenario(resources.resolve("scenario", args.scenario, "scenario"), cfg.geometry.footprint_radius_m,
                             unknown_is_occupied=cfg.map.unknown_is_occupied)
    from robotnav.runtime.wiring import build_sim_stack

    factory, mode = build_sim_stack, args.mode or cfg.navigation.mode
    mission = Mission(cfg, scenario, seed=args.seed, realtime=args.realtime)
    tty = sys.stdout.isatty()

    def progress(m) -> None:
        print(f"\r  t {m.clock.now():7.2f} s   to goal {m.distance_to_goal():6.2f} m   "
              f"speed {m.speed_mps():4.2f} m/s ", end="", flush=True)

    result = mission.run(factory, mode=mode, progress=progress if tty else None)
    if tty:
        print()
    summary = (f"{scenario.name} (seed {result['seed']}, {mode}): "
               f"{'reached' if result['reached'] else 'NOT reached'} in {result['time_s']:.2f} s, "
               f"path {result['path_length_m']:.2f} m, collisions {result['collisions']}, "
               f"min clearance {result['min_clearance_m']:.3f} m, end error "
               f"{result['end_error_m']:.3f} m, wall {result['wall_s']:.2f} s "
               f"({result['time_s'] / max(result['wall_s'], 1e-9):.0f}x real time)")
    print(summary)
    if json_out is not None:
        print(f"wrote {write_output(json_out, json.dumps(result, indent=2) + chr(10), '--json')}")
    if plot_out is not None:
        from robotnav.sim.plot import plot_mission

        with writing(plot_out, "--plot"):
            plot_mission(mission, plot_out)
        print(f"wrote {plot_out}")
    return exit_status(result)
