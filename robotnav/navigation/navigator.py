"""The hybrid navigator (paper §V, Figs. 13-14): global plan → local goals → DWA, plus replanning,
goal checking, stuck recovery and oscillation damping.

Each cycle, in this order: apply a finished plan; stop if the goal is reached; ask for a new plan
if the mode wants one; run the recovery behaviour in progress, or start the next one if no
progress was made for ``progress_window_s``; inside ``approach_radius_m`` of the goal (holonomic
base) drive the precise final approach; wait for the first path; else drive as the mode says.

The mode (:mod:`robotnav.navigation.modes`) is a strategy object handed in by wiring; the
behaviours (recovery, final approach, wait) are the classes of
:mod:`robotnav.navigation.behaviours`. The navigator never sees the true pose: it is handed the
localisation estimate and a view of the perceived world each cycle.
"""

from __future__ import annotations

import collections
import logging
import math
from typing import Any, Iterator, Protocol

from robotnav.core.errors import NoPath, PlanningError
from robotnav.core.types import ZERO_TWIST, Path, Pose2D, Twist2D
from robotnav.navigation import _path_kernels
from robotnav.navigation.behaviours import (
    BehaviourResult,
    BehaviourStatus,
    FinalApproach,
    RecoverySequence,
    Wait,
    at_goal,
)
from robotnav.navigation.local_goal import LocalGoalSelector
from robotnav.navigation.modes import Mode
from robotnav.navigation.params import NavigationParams
from robotnav.navigation.plan_process import ProcessPlanWorker, fork_available
from robotnav.navigation.plan_worker import PlanWorker
from robotnav.navigation.progress import OscillationDamper, ProgressChecker
from robotnav.navigation.types import Goal, MotionLimits, NavCommand, PlanFn, Status, WorldView

__all__ = ["Goal", "NavCommand", "Navigator", "PathHistory", "PlanFn", "Status", "WorldView"]

log = logging.getLogger(__name__)


class Worker(Protocol):
    """The planner's worker (:class:`PlanWorker` or :class:`ProcessPlanWorker`)."""

    @property
    def busy(self) -> bool: ...
    def submit_plan(self, now: float, grid: Any, start: tuple[float, float], goal: tuple[float, float],
                    dynamic_obstacles: tuple, tag: Any = None) -> bool: ...
    def poll(self, now: float) -> tuple[Any, Any] | None: ...
    def close(self) -> None: ...


def make_worker(params: NavigationParams, plan_fn: PlanFn | None, plans: bool, deterministic: bool) -> Worker:
    """The planner's worker: a child process (no lock shared with the loop) where the platform
    forks and ``plan_in_process`` is on, else a thread."""
    if plan_fn is not None and plans and params.plan_in_process and fork_available():
        return ProcessPlanWorker(deterministic, params.plan_latency_s, plan_fn)
    return PlanWorker(deterministic, params.plan_latency_s, plan_fn)


class PathHistory:
    """The paths applied, in bounded memory: the first of the current goal, the latest, the
    ``keep`` most recent, and how many there were."""

    def __init__(self, keep: int) -> None:
        self.first: Path | None = None
        self.recent: collections.deque[Path] = collections.deque(maxlen=keep)
        self.count = 0

    @property
    def latest(self) -> Path | None:
        return self.recent[-1] if self.recent else None

    def add(self, path: Path) -> None:
        if self.first is None:
            self.first = path
        self.recent.append(path)
        self.count += 1

    def new_goal(self) -> None:
        self.first = None

    def __iter__(self) -> Iterator[Path]:
        """The first path of the current goal (if no longer among the recent ones), then the recent."""
        if self.first is not None and not any(p is self.first for p in self.recent):
            yield self.first
        yield from self.recent

    def __len__(self) -> int:
        return sum(1 for _ in self)


class Navigator:
    def __init__(self, params: NavigationParams, *, mode: Mode, plan_fn: PlanFn | None, static_grid: Any,
                 limits: MotionLimits, footprint_radius_m: float, holonomic: bool,
                 deterministic: bool, worker: Worker | None = None) -> None:
        self.p = params
        self.mode = mode
        self.plan_fn = plan_fn
        # the path kernels load here, once (compiled per machine by ``robotnav warmup``), not
        # in the cycle that collects the first plan: a selector is built for every plan
        _path_kernels.warm_up()
        self.static_grid = static_grid
        self.limits = limits
        self.footprint_radius_m = footprint_radius_m
        self.holonomic = holonomic
        self.worker = worker if worker is not None else make_worker(params, plan_fn, mode.plans, deterministic)
        self.progress = ProgressChecker(params.progress_window_s, params.progress_min_m)
        self.damper = OscillationDamper(params.oscillation_window_s, params.oscillation_flips,
                                        params.oscillation_hold_s,
                                        deadband_mps=params.oscillation_deadband_mps,
                                        deadband_radps=params.oscillation_deadband_radps,
                                        damped_fraction=params.oscillation_damped_fraction)
        self.recovery = RecoverySequence.from_params(params, limits, footprint_radius_m)
        self.goal: Goal | None = None
        self.path: Path | None = None
        self.paths = PathHistory(params.history_paths)  # for plots and metrics, bounded
        self.selector: LocalGoalSelector | None = None
        self._approach: FinalApproach | None = None
        self._wait_for_path = Wait(lambda: self.selector is not None, "waiting for the first path")
        self.status = Status.IDLE
        self.reason = ""
        self._last_plan_t = -math.inf
        # a periodic replan's request or result that falls in a busy cycle (WorldView.busy: it
        # processed a new scan) waits for the next cycle, one cycle at most: the path in use is
        # still good, and the scan's cycle is the loop's dearest (a replan for a reason never waits)
        self._held_plan: tuple | None = None
        self._periodic_held = False
        self._progress_mark = 0.0
        self.counters = {"replans": 0, "plans_kept": 0, "plan_failures": 0, "recoveries": 0, "no_admissible": 0,
                         "oscillations": 0}

    @property
    def controller(self) -> Any:
        """The local controller the mode drives with (DWA)."""
        return self.mode.controller

    # goals -----------------------------------------------------------------------------------
    def set_goal(self, goal: Goal, now: float, pose: Pose2D) -> None:
        self.goal = goal
        self.path, self.selector = None, None
        self.mode.new_goal()
        self.paths.new_goal()
        self._approach = FinalApproach(goal, self.p, self.limits)
        self.status = Status.PLANNING if self.mode.plans else Status.DRIVING
        self.reason = ""
        self.recovery.reset()
        self.recovery.cancel()
        self.progress.reset(now, pose.x, pose.y)
        self._progress_mark = self._progress_measure(pose)
        self._last_plan_t = -math.inf
        self._held_plan, self._periodic_held = None, False

    def cancel(self) -> None:
        """Drop the goal: stand still (IDLE) until the next :meth:`set_goal`."""
        self.goal = None
        self.path, self.selector, self.tracker = None, None, None
        self.status, self.reason = Status.IDLE, "cancelled"
        self._held_plan, self._periodic_held = None, False
        self._recovery = None

    def close(self) -> None:
        self.worker.close()

    def wait_for_due_plan(self, now: float) -> None:
        """Simulation only: wait (outside the cycle) for a plan that is due at ``now`` but still
        being computed (``Worker.wait_due``), so that :meth:`step`'s poll does not block."""
        wait = getattr(self.worker, "wait_due", None)
        if wait is not None:
            wait(now)

    # the cycle ---------------------------------------------------------------------------------
    def step(self, now: float, pose: Pose2D, velocity: Twist2D, view: WorldView) -> NavCommand:
        g = self.goal
        if g is None or self.status in (Status.REACHED, Status.FAILED, Status.IDLE):
            return NavCommand(ZERO_TWIST, self.status if g else Status.IDLE, self.reason)
        self._collect_plan(now, pose, view)
        if self.status is Status.FAILED:
            return NavCommand(ZERO_TWIST, self.status, self.reason)
        d_goal = math.hypot(g.x - pose.x, g.y - pose.y)
        if at_goal(g, pose, self.p):
            self.status, self.reason = Status.REACHED, f"goal reached ({d_goal * 100:.1f} cm)"
            log.info("navigator: %s", self.reason)
            return NavCommand(ZERO_TWIST, self.status, self.reason)

        self._maybe_replan(now, pose, view)

        # stuck detection and recovery
        if self.recovery.active is not None:
            return self._recover(now, pose, view)
        measure = self._progress_measure(pose)
        if measure - self._progress_mark >= self.p.recovery_reset_progress_m:
            self.recovery.reset()  # real progress since the last recovery: start afresh
            self._progress_mark = measure
        if self.progress.stuck(now, pose.x, pose.y):
            return self._start_recovery(now, pose, view)

        if d_goal <= self.p.approach_radius_m and self.holonomic and self._approach is not None:
            self.status = Status.APPROACH
            res = self._approach.step(now, pose, view)
            return NavCommand(res.twist, self.status, res.reason, (g.x, g.y))

        if self.mode.plans:
            wait = self._wait_for_path.step(now, pose, view)
            if wait.status is BehaviourStatus.RUNNING:
                self.status = Status.PLANNING
                return NavCommand(wait.twist, self.status, wait.reason)
        self.status = Status.DRIVING
        cmd = self.mode.drive(now, pose, velocity, view, g, self.selector, self._speed_limit(d_goal))
        if not cmd.admissible:
            self.counters["no_admissible"] += 1
            return NavCommand(ZERO_TWIST, self.status, cmd.reason, cmd.local_goal)
        return NavCommand(self.damper_apply(now, cmd.twist), self.status, cmd.reason, cmd.local_goal)

    def damper_apply(self, now: float, tw: Twist2D) -> Twist2D:
        before = self.damper.detections
        out = self.damper.apply(now, tw)
        if self.damper.detections != before:
            self.counters["oscillations"] += 1
            log.info("navigator: flip-flop between opposite commands detected; damping")
        return out

    # helpers -----------------------------------------------------------------------------------
    def _progress_measure(self, pose: Pose2D) -> float:
        if self.selector is not None:
            return self.selector.progress_m()
        if self.goal is None:
            return 0.0
        return -math.hypot(self.goal.x - pose.x, self.goal.y - pose.y)

    def _speed_limit(self, d_goal: float) -> float:
        """Slow down to stop at the goal (at ``goal_decel_fraction`` of the acceleration limit)."""
        a = self.p.goal_decel_fraction * min(self.limits.max_ax_mps2, self.limits.max_ay_mps2)
        return max(self.p.approach_speed_mps, math.sqrt(2.0 * a * max(d_goal - self.p.xy_goal_tolerance_m, 0.0)))

    # planning ----------------------------------------------------------------------------------
    def _request_plan(self, now: float, pose: Pose2D, view: WorldView, why: str) -> None:
        if self.plan_fn is None or not self.mode.plans or self.goal is None:
            return
        grid = self.mode.planning_grid(self.static_grid, view)
        start, goal = (pose.x, pose.y), (self.goal.x, self.goal.y)
        if self.worker.submit_plan(now, grid, start, goal, self.mode.planner_obstacles(view), tag=why):
            self._last_plan_t = now
            log.debug("navigator: replan (%s)", why)

    def _collect_plan(self, now: float, pose: Pose2D, view: WorldView) -> None:
        got, self._held_plan = self._held_plan, None
        if got is None:
            got = self.worker.poll(now)
            if got is not None and got[1] == "periodic" and view.busy and self.selector is not None:
                self._held_plan = got
                return
        if got is None:
            return
        outcome, why = got
        if isinstance(outcome, BaseException):
            self.counters["plan_failures"] += 1
            if self.path is None and isinstance(outcome, PlanningError):
                log.warning("navigator: planning failed (%s): %s", why, outcome)
            if not isinstance(outcome, PlanningError):
                log.error("navigator: planner crashed: %r", outcome)
            if self.path is None and isinstance(outcome, NoPath) and self.mode.no_path_is_final:
                self.status, self.reason = Status.FAILED, f"no path: {outcome}"
            return
        p = self.p
        lookahead = math.inf if p.local_goal == "key_point" else p.lookahead_m
        selector = LocalGoalSelector(outcome.path, lookahead, p.key_point_reached_m, p.path_lookbehind_m,
                                     blend_m=p.key_point_blend_m)
        xy = (pose.x, pose.y)
        selector.update(xy)
        if self.selector is not None and self.mode.keeps_path(why, self.selector, selector, xy, view):
            self.counters["plans_kept"] += 1
            return
        self.counters["replans"] += 1
        self.path = outcome.path
        self.paths.add(outcome.path)
        self.selector = selector
        self.mode.on_path(outcome.path)
        self._progress_mark = self.selector.progress_m()

    def _maybe_replan(self, now: float, pose: Pose2D, view: WorldView) -> None:
        if not self.mode.plans or self.worker.busy or self._held_plan is not None:
            return
        if self.selector is None:
            if now - self._last_plan_t >= self.p.plan_retry_s:  # first plan, retried while failing
                self._request_plan(now, pose, view, "new goal")
            return
        why = self.mode.replan_reason(now, pose, self.selector, self._last_plan_t, view)
        if why == "periodic" and view.busy and not self._periodic_held:
            self._periodic_held = True  # still due in the next cycle
            return
        self._periodic_held = False
        if why is not None:
            self._request_plan(now, pose, view, why)

    # recovery ----------------------------------------------------------------------------------
    def _start_recovery(self, now: float, pose: Pose2D, view: WorldView) -> NavCommand:
        rec = self.recovery
        if rec.exhausted:
            self.status = Status.FAILED
            self.reason = (f"stuck: less than {self.p.progress_min_m:g} m in {self.p.progress_window_s:g} s "
                           f"after {self.p.recovery_rounds} recovery rounds")
            log.error("navigator: %s", self.reason)
            return NavCommand(ZERO_TWIST, self.status, self.reason)
        behaviour = rec.begin(now)
        self.counters["recoveries"] += 1
        log.warning("navigator: no progress for %.0f s; recovery %d/%d: %s", self.p.progress_window_s,
                    rec.attempts, rec.total, behaviour.name)
        return self._recover(now, pose, view)

    def _recover(self, now: float, pose: Pose2D, view: WorldView) -> NavCommand:
        res: BehaviourResult = self.recovery.step(now, pose, view)
        self.status = Status.RECOVERING
        if res.done:
            if res.status is BehaviourStatus.FAILED:
                log.info("navigator: %s", res.reason)
            self.progress.reset(now, pose.x, pose.y)
            if res.replan:
                self._request_plan(now, pose, view, res.replan)
        return NavCommand(res.twist, self.status, res.reason, clear_local_layer=res.clear_local_layer)
