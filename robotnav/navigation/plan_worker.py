"""Global planning beside the control loop, in a worker thread.

A replan never delays a control cycle: the loop submits a request and keeps following the last
good path. On the robot a result is applied as soon as the worker finishes. In simulation the
result is applied exactly ``latency_s`` of simulated time after the request (waiting for the worker
if it is slower), so runs stay deterministic whatever the machine's speed.
"""

from __future__ import annotations

import concurrent.futures as cf
from typing import Any, Callable


class PlanWorker:
    def __init__(self, deterministic: bool, latency_s: float) -> None:
        self.deterministic = deterministic
        self.latency_s = latency_s
        self._pool = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="planner")
        self._pending: tuple[float, cf.Future, Any] | None = None

    @property
    def busy(self) -> bool:
        return self._pending is not None

    def submit(self, now: float, fn: Callable[[], Any], tag: Any = None) -> bool:
        """Start a plan unless one is already running; returns whether it was started."""
        if self._pending is not None:
            return False
        self._pending = (now, self._pool.submit(_capture, fn), tag)
        return True

    def poll(self, now: float) -> tuple[Any, Any] | None:
        """``(outcome, tag)`` once the result is due, else None. ``outcome`` is the planner's
        result or the exception it raised."""
        if self._pending is None:
            return None
        t_req, fut, tag = self._pending
        if self.deterministic:
            if now < t_req + self.latency_s:
                return None
            outcome = fut.result()
        else:
            if not fut.done():
                return None
            outcome = fut.result()
        self._pending = None
        return outcome, tag

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._pending = None


def _capture(fn: Callable[[], Any]) -> Any:
    try:
        return fn()
    except Exception as e:  # handed to the navigator as a value: NoPath, StartOccupied, ...
        return e
