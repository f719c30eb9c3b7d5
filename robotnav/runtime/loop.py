"""A fixed-rate loop with absolute deadlines on the injected clock (donkeycar's Vehicle.start).

The same code runs on the robot (MonotonicClock: sleeps) and in the simulator (a clock whose
``sleep_until`` steps the world to the deadline). Per-stage compute times are measured with a
separate ``timer`` (performance counter, not used for scheduling) and summarised as p50/p99;
a cycle whose compute time exceeds the period is an overrun (on the robot it misses its deadline).

The loop's stop (:meth:`ControlLoop.request_stop`, or the ``stop`` flag it is given, e.g. the
process's :class:`robotnav.runtime.lifecycle.StopFlag`) ends it after the current cycle, and
interrupts its sleep whatever the rate: a clock that can be woken (``wait_until(t, stop)``, the
robot's MonotonicClock) is woken; any other (a simulated clock stepping its world) is slept on in
slices of at most :data:`SLEEP_SLICE_S`, which changes nothing a simulation computes.

The loop runs for days on the robot, so its timings live in fixed-size ring buffers: percentiles
are over the last ``history`` cycles, the cycle count, overruns and maximum over the whole run.

With ``freeze_gc`` the loop collects once before its first cycle and moves everything alive then
(modules, compiled kernels, maps, the stack itself: ~150 000 objects) out of the cyclic
collector's reach (``gc.freeze``) until it ends. Otherwise every full collection, due whenever the
long-lived objects have grown by a quarter, walks all of them inside some cycle: tens of ms here,
ten times that on a Pi. Frozen objects are still freed by reference counting; the loop unfreezes
them when it returns, so cycles among them are collected again afterwards. While it runs the
automatic collector is off: after each cycle the loop makes the collection the collector would
have made by then, if any (:func:`collect_due`), so a collection of the young objects (0.4-1 ms
here, a few times a mission) falls in the loop's sleep instead of inside a cycle, and garbage
with reference cycles is still freed as often as before.
"""

from __future__ import annotations

import contextlib
import dataclasses
import gc
import logging
import math
import threading
import time
from typing import Callable, Protocol, runtime_checkable

import numpy as np

from robotnav.core.clock import Clock, Waitable

log = logging.getLogger(__name__)

SLEEP_SLICE_S = 0.05
"""Longest single sleep on a clock that cannot be woken: the stop's worst-case latency there."""


class StopEvent(Waitable, Protocol):
    def set(self) -> None: ...
    def is_set(self) -> bool: ...


@runtime_checkable
class WakeableClock(Protocol):
    def now(self) -> float: ...
    def wait_until(self, t: float, stop: Waitable) -> bool: ...


#: cycles whose timings are kept for percentiles (~55 min at 20 Hz; 0.5 MB per stage)
DEFAULT_HISTORY = 1 << 16


class RingBuffer:
    """The last ``capacity`` floats appended, in a preallocated array."""

    __slots__ = ("_buf", "_n")

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self._buf = np.full(int(capacity), np.nan)  # written now: resident from the start, no growth
        self._n = 0  # appended in all

    def append(self, x: float) -> None:
        self._buf[self._n % len(self._buf)] = x
        self._n += 1

    @property
    def total(self) -> int:
        """How many were appended (also those already overwritten)."""
        return self._n

    def __len__(self) -> int:
        return min(self._n, len(self._buf))

    def last(self) -> float:
        """The newest value (NaN when empty), without copying the buffer."""
        return float(self._buf[(self._n - 1) % len(self._buf)]) if self._n else math.nan

    def values(self) -> np.ndarray:
        """The kept values, oldest first (a copy)."""
        cap = len(self._buf)
        if self._n <= cap:
            return self._buf[:self._n].copy()
        i = self._n % cap
        return np.concatenate([self._buf[i:], self._buf[:i]])


class Stages:
    """Timing of named stages within one cycle: ``with stages("perception"): ...``."""

    def __init__(self, timer: Callable[[], float], history: int | None = None) -> None:
        self._timer = timer
        self._history = DEFAULT_HISTORY if history is None else history
        self.samples: dict[str, RingBuffer] = {}

    def __call__(self, name: str) -> _StageTimer:
        return _StageTimer(self, name)

    def add(self, name: str, seconds: float) -> None:
        buf = self.samples.get(name)
        if buf is None:
            buf = self.samples[name] = RingBuffer(self._history)
        buf.append(seconds)


class _StageTimer:
    __slots__ = ("_stages", "_name", "_t0")

    def __init__(self, stages: Stages, name: str) -> None:
        self._stages, self._name = stages, name

    def __enter__(self):
        self._t0 = self._stages._timer()
        return self

    def __exit__(self, *exc) -> None:
        self._stages.add(self._name, self._stages._timer() - self._t0)


class CycleBody(Protocol):
    def cycle(self, now: float, stages: Stages) -> bool:
        """Run one control cycle; return False to end the loop (mission over)."""


@dataclasses.dataclass
class LoopReport:
    cycles: int
    overruns: int
    cycle_ms_p50: float
    cycle_ms_p99: float
    cycle_ms_max: float
    stage_ms: dict[str, dict[str, float]]

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class ControlLoop:
    """``history``: the ring buffers keep the last N cycle and stage timings (None: DEFAULT_HISTORY);
    ``stop``: the flag that ends the loop and wakes its sleep (default: its own event);
    ``freeze_gc``: collect once, then freeze the start-up objects for the run (module docstring)."""

    def __init__(self, clock: Clock, body: CycleBody, rate_hz: float,
                 timer: Callable[[], float] = time.perf_counter, history: int | None = None,
                 stop: StopEvent | None = None, freeze_gc: bool = False) -> None:
        if rate_hz <= 0:
            raise ValueError("rate_hz must be > 0")
        self.clock = clock
        self.body = body
        self.period_s = 1.0 / rate_hz
        self.timer = timer
        self.stages = Stages(timer, history)
        self.cycle_s = RingBuffer(DEFAULT_HISTORY if history is None else history)
        self.cycles = 0
        self.overruns = 0
        self.cycle_s_max = 0.0
        self._stop: StopEvent = stop if stop is not None else threading.Event()
        self.freeze_gc = bool(freeze_gc)
        self._collected = False  # the one full collection, before the first run's first cycle

    def request_stop(self) -> None:
        """Ask the loop to end after the current cycle (signal handlers call this)."""
        self._stop.set()

    def run(self, max_cycles: int | None = None) -> LoopReport:
        if not self.freeze_gc:
            return self._run(max_cycles)
        with _frozen_gc(collect=not self._collected):
            self._collected = True
            return self._run(max_cycles)

    def _run(self, max_cycles: int | None) -> LoopReport:
        t0 = self.clock.now()
        k = 0
        while not self._stop.is_set() and (max_cycles is None or k < max_cycles):
            deadline = t0 + k * self.period_s
            self._sleep_until(deadline)
            if self._stop.is_set():
                break
            start = self.timer()
            keep_going = self.body.cycle(self.clock.now(), self.stages)
            took = self.timer() - start
            self.cycle_s.append(took)
            self.cycles += 1
            self.cycle_s_max = max(self.cycle_s_max, took)
            k += 1
            if self.freeze_gc:
                collect_due()  # in the period's slack, not in a cycle
            if took > self.period_s:
                self.overruns += 1
                log.debug("cycle %d overran: %.1f ms > %.1f ms", k, took * 1e3, self.period_s * 1e3)
            # a late cycle does not trigger a burst of catch-up cycles: skip missed deadlines
            behind = self.clock.now() - (t0 + k * self.period_s)
            if behind > self.period_s:
                skip = int(behind / self.period_s)
                t0 += skip * self.period_s
            if keep_going is False:
                break
        return self.report()

    def _sleep_until(self, deadline: float) -> None:
        clock = self.clock
        if isinstance(clock, WakeableClock):
            clock.wait_until(deadline, self._stop)
            return
        while not self._stop.is_set():
            now = clock.now()
            if now >= deadline:
                return
            if now + SLEEP_SLICE_S >= deadline:  # the last slice: the clock decides what "reached" is
                clock.sleep_until(deadline)
                return
            clock.sleep_until(now + SLEEP_SLICE_S)

    def report(self) -> LoopReport:
        c = self.cycle_s.values() * 1e3 if len(self.cycle_s) else np.zeros(1)
        stage_ms = {name: {"p50": float(np.percentile(v.values() * 1e3, 50)),
                           "p99": float(np.percentile(v.values() * 1e3, 99))}
                    for name, v in self.stages.samples.items()}
        return LoopReport(cycles=self.cycles, overruns=self.overruns,
                          cycle_ms_p50=float(np.percentile(c, 50)), cycle_ms_p99=float(np.percentile(c, 99)),
                          cycle_ms_max=self.cycle_s_max * 1e3, stage_ms=stage_ms)


@contextlib.contextmanager
def _frozen_gc(collect: bool):
    """(Collect,) freeze what is alive for the block, unfreeze after. Freezing and unfreezing
    move whole generations (cheap); the collection walks every object (~0.1 s with numba loaded),
    so a loop run in slices (``run(max_cycles=...)`` again and again) collects on its first only."""
    if collect:
        gc.collect()
    gc.freeze()
    enabled = gc.isenabled()
    gc.disable()  # collect_due after each cycle instead
    try:
        yield
    finally:
        if enabled:
            gc.enable()
        gc.unfreeze()


def collect_due() -> int | None:
    """The collection the automatic collector would have made by now, if any: the oldest
    generation whose count is over its threshold, once the young one's is (CPython's rule,
    without its extra condition for the oldest, which the frozen start-up objects make cheap).
    Returns the generation collected, or None."""
    t0, t1, t2 = gc.get_threshold()
    c0, c1, c2 = gc.get_count()
    if t0 <= 0 or c0 <= t0:
        return None
    gen = 2 if c2 > t2 else 1 if c1 > t1 else 0
    gc.collect(gen)
    return gen
