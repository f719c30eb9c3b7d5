"""``robotnav plan MAP.yaml --start X Y --goal X Y``: plan a path on a map and print its metrics.

The inflation radius is the config's footprint radius plus ``map.inflation_margin_m`` unless
``--inflate`` gives it; planner parameters come from the config's ``planner`` section.
Start or goal outside the map or inside an inflated obstacle: exit 2; no path: exit 1; a
missing or malformed map: exit 2. Each is one line on stderr.

``--json`` also holds ``step_lengths_m`` (the search's steps, before key-point removal: the legs
of ``raw_path``) and ``fallback_used`` (true when the improved planner's adaptive search found no
path and the unit-step grid A* ran instead).
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import statistics

MAX_REPEAT = 1000  # a timing median needs tens, not millions
MAX_INFLATE_M = 10.0
JSON_KEYS = ("length_m", "turning_points", "total_turn_rad", "max_curvature_inv_m",
             "min_clearance_m", "path_nodes", "expanded_nodes", "plan_time_ms")


def add_parser(sub):
    p = sub.add_parser("plan", help="plan a path on a map (astar or improved A*) and print its metrics")
    p.add_argument("map", help="map_server YAML or a bundled map's name (e.g. lab)")
    p.add_argument("--start", nargs=2, type=float, required=True, metavar=("X", "Y"), help="start (m, map frame)")
    p.add_argument("--goal", nargs=2, type=float, required=True, metavar=("X", "Y"), help="goal (m, map frame)")
    p.add_argument("--planner", choices=("astar", "improved"), help="default: the config's planner.planner")
    p.add_argument("--no-smooth", action="store_true", help="improved: skip the Bézier smoothing")
    p.add_argument("--inflate", type=float, metavar="M", help="inflation radius (m) instead of footprint + margin")
    p.add_argument("--repeat", type=int, default=1, metavar="N", help="plan N times, report the median time")
    p.add_argument("--json", metavar="OUT", help="write the path and metrics as JSON")
    p.add_argument("--plot", metavar="OUT.png", help="draw the map, inflation, raw and final path, key points")
    p.add_argument("--config", default="sim", help="robot config: a file or a bundled name (default: %(default)s)")
    return p


def run(args) -> int:
    from robotnav.config import load_config
    from robotnav.core.errors import UsageError
    from robotnav.core.outputs import PLOT_SUFFIXES, check_output, write_output, writing
    from robotnav.maps.io import load_map
    from robotnav.planning import inflation_radius_m, make_planner, warm_up
    from robotnav.planning.base import steps_within

    if not 1 <= args.repeat <= MAX_REPEAT:
        raise UsageError(f"--repeat: expected a whole number from 1 to {MAX_REPEAT}, got {args.repeat}")
    if args.inflate is not None and not (math.isfinite(args.inflate) and 0 <= args.inflate <= MAX_INFLATE_M):
        raise UsageError(f"--inflate: expected a radius from 0 to {MAX_INFLATE_M:g} m, got {args.inflate:g}")
    json_out = check_output(args.json, "--json")
    plot_out = check_output(args.plot, "--plot", PLOT_SUFFIXES)
    from robotnav.core import resources

    cfg = load_config(resources.resolve("config", args.config, "--config"))
    args.map = str(resources.resolve("map", args.map, "map"))
    radius = inflation_radius_m(cfg) if args.inflate is None else float(args.inflate)
    grid = load_map(args.map, unknown_is_occupied=cfg.map.unknown_is_occupied)
    name = args.planner or cfg.planner.planner
    kwargs = {"smooth": False} if (name == "improved" and args.no_smooth) else {}
    planner = make_planner(name, grid, cfg.planner, radius, **kwargs)
    warm_up()  # load the compiled loops before timing
    times = []
    for _ in range(args.repeat):
        result = planner.plan(args.start, args.goal)
        times.append(result.metrics.plan_time_ms)
    metrics = dataclasses.replace(result.metrics, plan_time_ms=statistics.median(times)).as_dict()

    label = name + (" + Bézier" if result.smoothed else "")
    print(f"planner: {label}   map: {args.map} ({grid.shape[1]} x {grid.shape[0]} cells at "
          f"{grid.resolution:g} m)   inflation radius: {radius:.3f} m")
    for key in JSON_KEYS:
        v = metrics[key]
        print(f"  {key:20s} {v:.3f}" if isinstance(v, float) else f"  {key:20s} {v}")
    print(f"  {'key_points':20s} {len(result.path.key_points)}")
    steps = result.step_lengths_m
    if name == "improved":
        within = steps_within(steps, cfg.planner)
        print(f"  {'steps_in_bounds':20s} {within:.1%} of {len(steps)} search steps within "
              f"[{cfg.planner.l_min_m:g}, {cfg.planner.l_max_m:g}] m")
    if result.fallback:
        print("  (the adaptive search found no path: the unit-step grid A* fallback was used)")
    if args.repeat > 1:
        print(f"  median of {args.repeat} runs")
    if json_out is not None:
        data = {"path": result.path.points.tolist(), "key_points": result.path.key_points.tolist(),
                **{k: metrics[k] for k in JSON_KEYS},
                "raw_path": result.raw_points.tolist(), "planner": name,
                "smoothed": result.smoothed, "inflation_radius_m": radius,
                "step_lengths_m": steps.tolist(), "fallback_used": bool(result.fallback),
                "start": list(args.start), "goal": list(args.goal), "map": str(args.map)}
        print(f"wrote {write_output(json_out, json.dumps(data), '--json')}")
    if plot_out is not None:
        from robotnav.planning.plot import plot_plans

        with writing(plot_out, "--plot"):
            out = plot_plans(plot_out, grid, radius, [result], title=f"{pathlib.Path(args.map).stem}: {label}")
        print(f"wrote {out}")
    return 0
