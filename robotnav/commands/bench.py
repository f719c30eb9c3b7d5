"""``robotnav bench NAME``: run a benchmark (or ``all``), print its table, optionally write JSON."""

from __future__ import annotations

import importlib
import json

BENCHES = ("planning", "dwa", "raycast", "perception", "localization", "nav", "motors", "lidar",
           "mapping", "loop", "soak", "record", "startup")


def add_parser(sub):
    p = sub.add_parser("bench", help="run benchmarks (medians, ratios against in-run baselines)")
    p.add_argument("name", choices=BENCHES + ("all",), help="which benchmark")
    p.add_argument("--json", metavar="OUT", help="write the figures as JSON")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (smoke run)")
    p.add_argument("--hours", type=float, default=2.0, metavar="H",
                   help="soak: simulated hours of the looping patrol (default 2)")
    return p


def run(args) -> int:
    from robotnav.core.errors import UsageError
    from robotnav.core.outputs import check_output, write_output

    if not args.hours > 0:
        raise UsageError(f"--hours: expected a number of hours > 0, got {args.hours:g}")
    json_out = check_output(args.json, "--json")
    # "all" leaves out the soak: hours of simulated patrol are not a routine benchmark
    names = tuple(b for b in BENCHES if b != "soak") if args.name == "all" else (args.name,)
    results = {}
    for name in names:
        try:
            module = importlib.import_module(f"robotnav.bench.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"robotnav.bench.{name}" and args.name == "all":
                continue
            raise
        print(f"== bench {name} ==", flush=True)
        kwargs = {"hours": args.hours} if name == "soak" else {}
        results[name] = module.run(quick=args.quick, **kwargs)
    if json_out is not None:
        data = results if args.name == "all" else results[args.name]
        print(f"wrote {write_output(json_out, json.dumps(data, indent=2), '--json')}")
    return 0
