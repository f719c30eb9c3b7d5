"""Global planning beside the control loop, in a worker thread.

A replan never delays a control cycle: the loop submits a request and keeps following the last
good path. (The navigator uses :mod:`robotnav.navigation.plan_process` where it can: a thread
shares the interpreter lock with the loop.) On the robot a result is applied as soon as the worker finishes. In simulation the
result is applied exactly ``latency_s`` of simulated time after the request (waiting for the worker
if it is slower), so runs stay deterministic whatever the machine's speed.
"""

from __future__ import annotations

import concurrent.futures as cf
from typing import Any, Callable


class PlanWorker:
    def __init__(self, deterministic: bool, latency_s: float,
                 plan_fn: Callable[[Any, tuple, tuple, tuple], Any] | None = None) -> None:
        self.deterministic = deterministic
        self.latency_s = latency_s
        self._plan_fn = plan_fn
        self._pool = cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="planner")
        self._pool.submit(int)  # start the thread now, not inside the first replan's cycle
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

    def submit_plan(self, now: float, grid, start, goal, dynamic_obstacles, tag: Any = None) -> bool:
        """``submit`` of ``plan_fn(grid, start, goal, dynamic_obstacles)`` (the interface of
        :class:`robotnav.navigation.plan_process.ProcessPlanWorker`)."""
        fn = self._plan_fn
        if fn is None:
            raise ValueError("PlanWorker.submit_plan needs the plan_fn given at construction")
        return self.submit(now, lambda: fn(grid, start, goal, dynamic_obstacles), tag=tag)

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

    def wait_due(self, now: float) -> None:
        """Simulation (``deterministic``): if the pending plan is due at ``now``, wait for the
        worker to finish it (see :meth:`ProcessPlanWorker.wait_due`: the simulator's wait, not
        the cycle's)."""
        if self.deterministic and self._pending is not None and now >= self._pending[0] + self.latency_s:
            cf.wait([self._pending[1]])

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._pending = None


def _capture(fn: Callable[[], Any]) -> Any:
    try:
        return fn()
    except Exception as e:  # handed to the navigator as a value: NoPath, StartOccupied, ...
        return e
