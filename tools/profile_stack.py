"""Where a simulated mission's control cycle spends its time, call by call.

    .venv/bin/python tools/profile_stack.py config/scenarios/lab_dynamic.yaml [--mode hybrid]

It wraps the public methods of the stack's parts (localiser, perception, navigator, DWA, safety,
drivers) with timers, runs ``robotnav sim`` and prints count, total, median and p99 per method,
raw and normalised by the heapq A* reference of ``robotnav bench planning`` timed after the run
(``ms * 64 / reference_ms``: the machine the issue's targets are stated for).
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np

import robotnav.runtime.wiring as wiring
from robotnav.cli import main as robotnav_main

TIMES: dict[str, list[float]] = collections.defaultdict(list)
METHODS = {
    "localizer": ("on_imu", "on_wheel_state", "on_scan", "estimate"),
    "perception": ("update", "moving_tracks", "costmap", "costmap_field"),
    "navigator": ("step",),
    "safety": ("filter",),
    "lidar": ("latest_scan",),
    "imu": ("read_samples",),
    "motors": ("latest_state", "command"),
}


def _wrap(obj, name: str) -> None:
    f = getattr(obj, name)
    key = f"{type(obj).__name__}.{name}"

    def timed(*a, **k):
        t = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            TIMES[key].append(time.perf_counter() - t)

    setattr(obj, name, timed)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scenario")
    ap.add_argument("--mode", default="hybrid")
    args = ap.parse_args()
    original = wiring.build_stack

    def build(*a, **k):
        stack = original(*a, **k)
        for part, names in METHODS.items():
            for n in names:
                _wrap(getattr(stack, part), n)
        _wrap(stack.navigator.controller, "compute")
        return stack

    wiring.build_stack = build
    robotnav_main(["--log-level", "warning", "sim", args.scenario, "--mode", args.mode])
    from robotnav.bench import reference_ms

    ref = reference_ms(5)
    k = 64.0 / ref
    print(f"reference (heapq A* on lab 160 x 200): {ref:.1f} ms; normalised = raw x {k:.3f}")
    print(f"{'method':36s} {'calls':>6s} {'total ms':>9s} {'median':>8s} {'p99':>8s} {'norm p50':>9s} {'norm p99':>9s}")
    for key, v in sorted(TIMES.items(), key=lambda kv: -sum(kv[1])):
        ms = np.array(v) * 1e3
        p50, p99 = np.median(ms), np.percentile(ms, 99)
        print(f"{key:36s} {len(ms):6d} {ms.sum():9.1f} {p50:8.3f} {p99:8.3f} {p50 * k:9.3f} {p99 * k:9.3f}")


if __name__ == "__main__":
    main()
