"""Whether two ``robotnav sim --json`` outputs are the same run, wall-clock figures aside.

    .venv/bin/python tools/sim_json_diff.py before.json after.json

Compares every value (nested keys and list items flattened) except the ones that measure the
machine: ``cycle_ms_*``, ``stage_ms``, ``wall_s`` and ``overruns``. Prints the first differences
and their count; exits 1 when there are any (a change meant to keep behaviour, e.g. a faster
kernel, must give 0).
"""

from __future__ import annotations

import json
import sys

WALL_CLOCK = ("cycle_ms_", "stage_ms", "wall_s", "overruns")


def flatten(o, path: str = ""):
    if isinstance(o, dict):
        for k, v in o.items():
            yield from flatten(v, f"{path}.{k}")
    elif isinstance(o, list):
        for i, v in enumerate(o):
            yield from flatten(v, f"{path}[{i}]")
    else:
        yield path, o


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    with open(argv[0]) as fa, open(argv[1]) as fb:
        a, b = dict(flatten(json.load(fa))), dict(flatten(json.load(fb)))
    keys = sorted(set(a) | set(b))
    diffs = [(k, a.get(k), b.get(k)) for k in keys
             if not any(w in k for w in WALL_CLOCK) and a.get(k) != b.get(k)]
    for k, x, y in diffs[:40]:
        print(f"{k}: {x!r} -> {y!r}")
    print(f"{len(diffs)} differing values of {len(keys)} (wall-clock figures ignored)")
    return 1 if diffs else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
