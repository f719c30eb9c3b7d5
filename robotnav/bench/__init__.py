"""Benchmarks: each module ``robotnav/bench/<name>.py`` has ``run(quick: bool) -> dict``.

A benchmark prints medians of repeated runs next to a baseline measured in the same run, and
returns its figures for ``--json``. Timings are never asserted in tests.
"""

from __future__ import annotations

import statistics
import time
from typing import Callable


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
