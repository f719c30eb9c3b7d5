"""Benchmarks: each module ``robotnav/bench/<name>.py`` has ``run(quick: bool) -> dict``.

A benchmark prints medians of repeated runs next to a baseline measured in the same run, and
returns its figures for ``--json``. Timings are never asserted in tests.
"""

from __future__ import annotations

import statistics
import time
from typing import Callable

#: the reference workload's time on the machine the issue's targets are stated for (ms)
REFERENCE_TARGET_MS = 64.0


def median_ms(fn: Callable[[], object], repeat: int, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` in milliseconds over ``repeat`` runs (after ``warmup``)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def reference_ms(repeat: int = 5) -> float:
    """Median time (ms) of the reference workload: the heapq A* baseline of ``bench planning`` on
    ``lab`` at 0.05 m (160 x 200). Timed figures are normalised by it: ``figure * 64 / ref``."""
    from robotnav.bench.planning import INFLATION_RADIUS_M, baseline_astar
    from robotnav.maps.bundled import TASKS, bundled_map_path
    from robotnav.maps.io import load_map
    from robotnav.planning import make_planner

    grid = load_map(bundled_map_path("lab"))
    start, goal = TASKS["lab"]
    pg = make_planner("improved", grid, None, INFLATION_RADIUS_M).pg
    rows = pg.free.astype(bool).tolist()
    s_cell, g_cell = pg.attach(start, "start"), pg.attach(goal, "goal")
    return median_ms(lambda: baseline_astar(rows, s_cell, g_cell), repeat)


def normalised(figure_ms: float, ref_ms: float) -> float:
    """A time as it would read where the reference takes 64 ms."""
    return figure_ms * REFERENCE_TARGET_MS / ref_ms
