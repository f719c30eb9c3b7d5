"""The real clock, counted from the start of a mission.

Hardware in the loop runs on ``time.monotonic()``, as on the robot; the mission's times (the
world's, the drivers' stamps, the loop's deadlines, the fault schedule, the JSON) are seconds
since the mission began, so a report reads like the simulator's.
"""

from __future__ import annotations

import time

from robotnav.core.clock import Waitable


class MissionClock:
    """``time.monotonic()`` minus the moment the clock was made: a real, monotonic clock that
    reads 0 at the start. Sleeps wake on absolute deadlines; ``wait_until`` also on a stop flag
    (the ControlLoop's stop), like :class:`robotnav.core.clock.MonotonicClock`."""

    def __init__(self) -> None:
        self.origin = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self.origin

    def sleep_until(self, t: float) -> None:
        dt = t - self.now()
        if dt > 0:
            time.sleep(dt)

    def wait_until(self, t: float, stop: Waitable) -> bool:
        dt = t - self.now()
        while dt > 0:
            if stop.wait(dt):
                return False
            dt = t - self.now()
        return True
