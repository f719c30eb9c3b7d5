"""Clocks. Every component that needs time takes one; nothing calls time.time().

``MonotonicClock`` is the real clock for the robot. ``SimClock`` is advanced by hand (tests, the
simulator); its ``sleep_until`` jumps time forward so a loop runs as fast as the CPU allows.
``PacedSimClock`` is a SimClock that also waits for the wall clock (the simulator's real-time mode).
"""

from __future__ import annotations

import threading
import time
from typing import Protocol, runtime_checkable


@runtime_checkable
class Clock(Protocol):
    def now(self) -> float:
        """Seconds, monotonic."""

    def sleep_until(self, t: float) -> None:
        """Block until ``now() >= t`` (returns at once if already past)."""


class Waitable(Protocol):
    def wait(self, timeout: float | None = None) -> bool:
        """Block up to ``timeout`` s; True once set (``threading.Event.wait``)."""


class MonotonicClock:
    """The real clock: time.monotonic(), with sleeps that wake on an absolute deadline."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        dt = t - time.monotonic()
        if dt > 0:
            time.sleep(dt)

    def wait_until(self, t: float, stop: Waitable) -> bool:
        """Like :meth:`sleep_until`, but return False as soon as ``stop`` is set (a
        ``threading.Event``, or the signal-safe flag of robotnav.runtime.lifecycle): a shutdown
        never waits out a long period. True if ``t`` was reached."""
        dt = t - time.monotonic()
        while dt > 0:
            if stop.wait(dt):
                return False
            dt = t - time.monotonic()
        return True


class SimClock:
    """Simulated time, advanced explicitly. Thread-safe; never goes backwards."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def advance(self, dt: float) -> float:
        if dt < 0:
            raise ValueError(f"SimClock cannot go backwards (dt={dt})")
        with self._lock:
            self._t += dt
            return self._t

    def set(self, t: float) -> None:
        with self._lock:
            if t < self._t:
                raise ValueError(f"SimClock cannot go backwards ({t} < {self._t})")
            self._t = float(t)

    def sleep_until(self, t: float) -> None:
        with self._lock:
            if t > self._t:
                self._t = float(t)


class PacedSimClock(SimClock):
    """Simulated time that never runs ahead of the wall clock (real-time mode)."""

    def __init__(self, start: float = 0.0, wall: Clock | None = None) -> None:
        super().__init__(start)
        self._wall = wall or MonotonicClock()
        self._wall0 = self._wall.now()
        self._sim0 = float(start)

    def sleep_until(self, t: float) -> None:
        self._wall.sleep_until(self._wall0 + (t - self._sim0))
        super().sleep_until(t)

    def resync(self) -> None:
        """Pace from here: simulated time now is wall time now (after a slow start-up, so the
        simulation does not race to catch up with the seconds spent loading)."""
        self._wall0, self._sim0 = self._wall.now(), self.now()
