"""The hybrid navigator (paper §V, Figs. 13-14): global plan → local goals → DWA, plus replanning,
goal checking, stuck recovery and oscillation damping. Also the comparison modes:

- ``hybrid``: improved A* on the current costmap (static map + local obstacle layer, dynamic
  obstacles passed for d in eqs. 3-4), replanned on triggers; DWA drives to local goals taken
  from the path's key points and avoids the tracked moving obstacles.
- ``astar`` / ``improved``: that planner's path on the static map followed by a pure-pursuit
  tracker, no DWA (the safety layer still stops the robot).
- ``dwa``: DWA straight at the goal, no global path (falls into local minima, as the paper shows).

The navigator never sees the true pose: it is handed the localisation estimate and a view of the
perceived world each cycle.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
from typing import Any, Callable, Sequence

import numpy as np

from robotnav.core.errors import NoPath, PlanningError
from robotnav.core.types import ZERO_TWIST, Path, Pose2D, Twist2D, wrap_angle
from robotnav.navigation.local_goal import LocalGoalSelector
from robotnav.navigation.params import NavigationParams
from robotnav.navigation.plan_process import ProcessPlanWorker, fork_available
from robotnav.navigation.plan_worker import PlanWorker
from robotnav.navigation.progress import OscillationDamper, ProgressChecker
from robotnav.navigation.tracker import PurePursuit

log = logging.getLogger(__name__)


class Status(enum.Enum):
    IDLE = "idle"
    PLANNING = "planning"
    DRIVING = "driving"
    APPROACH = "approach"
    RECOVERING = "recovering"
    REACHED = "reached"
    FAILED = "failed"


@dataclasses.dataclass(frozen=True)
class Goal:
    x: float
    y: float
    yaw: float | None = None


class WorldView:
    """What perception knows this cycle (all in the map frame).

    ``static_field`` is the static map's clearance (free to read every cycle); the costmap (static
    map + local obstacle layer) and its field are built only when asked for, since a distance
    transform of the whole map is too dear for every cycle: the navigator reads them at the
    planner's rate, and DWA sees unmapped things through the scan points instead.
    """

    def __init__(self, static_field, costmap_fn: Callable[[], Any], field_fn: Callable[[], Any],
                 scan_points_xy: np.ndarray | None, moving_obstacles: Sequence[tuple]) -> None:
        self.static_field = static_field
        self._costmap_fn, self._field_fn = costmap_fn, field_fn
        self.scan_points_xy = scan_points_xy
        self.moving_obstacles = moving_obstacles  # (x, y, vx, vy, radius_m), predicted to now

    @classmethod
    def fixed(cls, costmap, scan_points_xy=None, moving_obstacles=()) -> WorldView:
        """A view of an unchanging costmap (tests, tools)."""
        return cls(costmap.distance, lambda: costmap, lambda: costmap.distance, scan_points_xy,
                   moving_obstacles)

    @property
    def costmap(self):
        return self._costmap_fn()

    @property
    def field(self):
        return self._field_fn()


@dataclasses.dataclass(frozen=True)
class NavCommand:
    twist: Twist2D
    status: Status
    reason: str = ""
    local_goal: tuple[float, float] | None = None
    clear_local_layer: bool = False


PlanFn = Callable[[Any, tuple[float, float], tuple[float, float], Sequence[tuple]], Any]
"""plan_fn(grid, start_xy, goal_xy, dynamic_obstacles) -> result with ``.path`` (Path)."""


def _make_worker(params: NavigationParams, plan_fn: PlanFn | None, deterministic: bool):
    """The planner's worker: a child process (no lock shared with the loop) where the platform
    forks and ``plan_in_process`` is on, else a thread."""
    if plan_fn is not None and params.mode != "dwa" and params.plan_in_process and fork_available():
        return ProcessPlanWorker(deterministic, params.plan_latency_s, plan_fn)
    return PlanWorker(deterministic, params.plan_latency_s, plan_fn)


class Navigator:
    RECOVERY_STEPS = ("clear", "rotate", "backup", "replan")
    BLOCKED_CHECK_PERIOD_S = 0.25  # the costmap check runs at 4 Hz, not every cycle

    def __init__(self, params: NavigationParams, *, plan_fn: PlanFn | None, static_grid,
                 controller, limits, footprint_radius_m: float, holonomic: bool,
                 deterministic: bool) -> None:
        self.p = params
        self.mode = params.mode
        self.plan_fn = plan_fn
        self.static_grid = static_grid
        self.controller = controller
        self.limits = limits
        self.footprint_radius_m = footprint_radius_m
        self.holonomic = holonomic
        self.worker = _make_worker(params, plan_fn, deterministic)
        self.progress = ProgressChecker(params.progress_window_s, params.progress_min_m)
        self.damper = OscillationDamper(params.oscillation_window_s, params.oscillation_flips,
                                        params.oscillation_hold_s)
        self.goal: Goal | None = None
        self.path: Path | None = None
        self.paths: list[Path] = []  # every path applied, for plots and metrics
        self.selector: LocalGoalSelector | None = None
        self.tracker: PurePursuit | None = None
        self.status = Status.IDLE
        self.reason = ""
        self._last_plan_t = -math.inf
        self._last_blocked_check_t = -math.inf
        self._recovery_index = 0
        self._recovery: dict | None = None
        self._progress_mark = 0.0
        self.counters = {"replans": 0, "plan_failures": 0, "recoveries": 0, "no_admissible": 0,
                         "oscillations": 0}

    # goals -----------------------------------------------------------------------------------
    def set_goal(self, goal: Goal, now: float, pose: Pose2D) -> None:
        self.goal = goal
        self.path, self.selector, self.tracker = None, None, None
        self.status = Status.PLANNING if self.mode != "dwa" else Status.DRIVING
        self.reason = ""
        self._recovery_index = 0
        self._recovery = None
        self.progress.reset(now, pose.x, pose.y)
        self._progress_mark = self._progress_measure(pose)
        self._last_plan_t = -math.inf

    def cancel(self) -> None:
        """Drop the goal: stand still (IDLE) until the next :meth:`set_goal`."""
        self.goal = None
        self.path, self.selector, self.tracker = None, None, None
        self.status, self.reason = Status.IDLE, "cancelled"
        self._recovery = None

    def close(self) -> None:
        self.worker.close()

    # the cycle ---------------------------------------------------------------------------------
    def step(self, now: float, pose: Pose2D, velocity: Twist2D, view: WorldView) -> NavCommand:
        if self.goal is None or self.status in (Status.REACHED, Status.FAILED, Status.IDLE):
            return NavCommand(ZERO_TWIST, self.status if self.goal else Status.IDLE, self.reason)
        self._collect_plan(now, pose)
        g = self.goal
        d_goal = math.hypot(g.x - pose.x, g.y - pose.y)
        yaw_ok = g.yaw is None or abs(wrap_angle(g.yaw - pose.yaw)) <= self.p.yaw_goal_tolerance_rad
        if d_goal <= self.p.xy_goal_tolerance_m and yaw_ok:
            self.status, self.reason = Status.REACHED, f"goal reached ({d_goal * 100:.1f} cm)"
            log.info("navigator: %s", self.reason)
            return NavCommand(ZERO_TWIST, self.status, self.reason)

        self._maybe_replan(now, pose, view)

        # stuck detection and recovery
        if self._recovery is not None:
            return self._run_recovery(now, pose, view)
        measure = self._progress_measure(pose)
        if measure - self._progress_mark >= 1.0:
            self._recovery_index = 0  # real progress since the last recovery: start afresh
            self._progress_mark = measure
        if self.progress.stuck(now, pose.x, pose.y):
            return self._start_recovery(now, pose, view)

        if d_goal <= self.p.approach_radius_m and self.holonomic:
            self.status = Status.APPROACH
            return NavCommand(self._approach(pose, d_goal), self.status, "final approach", (g.x, g.y))

        if self.mode in ("astar", "improved"):
            if self.tracker is None:
                return NavCommand(ZERO_TWIST, Status.PLANNING, "waiting for the first path")
            self.status = Status.DRIVING
            tw = self.tracker.command(pose, self._speed_limit(d_goal))
            return NavCommand(self.damper_apply(now, tw), self.status, "", None)

        if self.mode == "hybrid":
            if self.selector is None:
                return NavCommand(ZERO_TWIST, Status.PLANNING, "waiting for the first path")
            local = self.selector.update((pose.x, pose.y))
        else:  # dwa: straight at the goal
            local = np.array([g.x, g.y])
        self.status = Status.DRIVING
        res = self.controller.compute(pose, velocity, local, static_field=view.static_field,
                                      scan_points_xy=view.scan_points_xy,
                                      dynamic_obstacles=view.moving_obstacles,
                                      speed_limit_mps=self._speed_limit(d_goal))
        if not res.ok:
            self.counters["no_admissible"] += 1
            return NavCommand(ZERO_TWIST, self.status, res.reason, (float(local[0]), float(local[1])))
        return NavCommand(self.damper_apply(now, res.twist), self.status, "",
                          (float(local[0]), float(local[1])))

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
        a = min(self.limits.max_ax_mps2, self.limits.max_ay_mps2)
        return max(self.p.approach_speed_mps, math.sqrt(2.0 * 0.5 * a * max(d_goal - self.p.xy_goal_tolerance_m, 0.0)))

    def _approach(self, pose: Pose2D, d_goal: float) -> Twist2D:
        """Precise holonomic final approach: P control on position (and yaw if the goal has one)."""
        g = self.goal
        speed = min(self.p.approach_speed_mps, 1.2 * d_goal)
        bearing = math.atan2(g.y - pose.y, g.x - pose.x) - pose.yaw
        vx, vy = speed * math.cos(bearing), speed * math.sin(bearing)
        wz = 0.0
        if g.yaw is not None:
            wz = max(-self.limits.max_wz_radps, min(self.limits.max_wz_radps, 1.5 * wrap_angle(g.yaw - pose.yaw)))
        return Twist2D(vx, vy, wz)

    # planning ----------------------------------------------------------------------------------
    def _planning_grid(self, view: WorldView):
        return self.static_grid if self.mode in ("astar", "improved") else view.costmap

    def _request_plan(self, now: float, pose: Pose2D, view: WorldView, why: str) -> None:
        if self.plan_fn is None or self.mode == "dwa" or self.goal is None:
            return
        grid = self._planning_grid(view)
        start, goal = (pose.x, pose.y), (self.goal.x, self.goal.y)
        dyn = tuple((o[0], o[1], o[-1]) for o in view.moving_obstacles) if self.mode == "hybrid" else ()
        if self.worker.submit_plan(now, grid, start, goal, dyn, tag=why):
            self._last_plan_t = now
            log.debug("navigator: replan (%s)", why)

    def _collect_plan(self, now: float, pose: Pose2D) -> None:
        got = self.worker.poll(now)
        if got is None:
            return
        outcome, why = got
        if isinstance(outcome, BaseException):
            self.counters["plan_failures"] += 1
            if self.path is None and isinstance(outcome, (PlanningError,)):
                log.warning("navigator: planning failed (%s): %s", why, outcome)
            if not isinstance(outcome, PlanningError):
                log.error("navigator: planner crashed: %r", outcome)
            if self.path is None and isinstance(outcome, NoPath) and self.mode in ("astar", "improved"):
                self.status, self.reason = Status.FAILED, f"no path: {outcome}"
            return
        self.counters["replans"] += 1
        self.path = outcome.path
        self.paths.append(outcome.path)
        self.selector = LocalGoalSelector(self.path, self.p.lookahead_m, self.p.key_point_reached_m)
        self.selector.update((pose.x, pose.y))
        if self.mode in ("astar", "improved"):
            self.tracker = PurePursuit(LocalGoalSelector(self.path, self.p.lookahead_m, self.p.key_point_reached_m),
                                       self.p.tracker_lookahead_m, self.limits.max_vx_mps,
                                       self.limits.max_wz_radps, self.holonomic)
        self._progress_mark = self.selector.progress_m()

    def _maybe_replan(self, now: float, pose: Pose2D, view: WorldView) -> None:
        if self.mode == "dwa" or self.worker.busy:
            return
        if self.path is None:
            if now - self._last_plan_t >= 1.0:  # first plan, retried each second while failing
                self._request_plan(now, pose, view, "new goal")
            return
        if self.mode in ("astar", "improved"):
            if self.selector.distance_from_path((pose.x, pose.y)) > self.p.replan_deviation_m:
                self._request_plan(now, pose, view, "strayed from the path")
            return
        if self.selector.distance_from_path((pose.x, pose.y)) > self.p.replan_deviation_m:
            self._request_plan(now, pose, view, "strayed from the path")
        elif now - self._last_blocked_check_t >= self.BLOCKED_CHECK_PERIOD_S and self._path_blocked(now, view):
            self._request_plan(now, pose, view, "path blocked")
        elif self.p.planner_frequency_hz > 0 and now - self._last_plan_t >= 1.0 / self.p.planner_frequency_hz:
            self._request_plan(now, pose, view, "periodic")

    def _path_blocked(self, now: float, view: WorldView) -> bool:
        self._last_blocked_check_t = now
        s0 = self.selector.progress_m()
        s = np.arange(s0 + 0.2, s0 + self.p.blocked_check_m, 0.1)
        if not len(s):
            return False
        pts = self.selector.points_at(s)
        return bool(np.any(view.field.distance_at(pts) < self.footprint_radius_m))

    # recovery ----------------------------------------------------------------------------------
    def _start_recovery(self, now: float, pose: Pose2D, view: WorldView) -> NavCommand:
        total = self.p.recovery_rounds * len(self.RECOVERY_STEPS)
        if self._recovery_index >= total:
            self.status = Status.FAILED
            self.reason = (f"stuck: less than {self.p.progress_min_m:g} m in {self.p.progress_window_s:g} s "
                           f"after {self.p.recovery_rounds} recovery rounds")
            log.error("navigator: %s", self.reason)
            return NavCommand(ZERO_TWIST, self.status, self.reason)
        step = self.RECOVERY_STEPS[self._recovery_index % len(self.RECOVERY_STEPS)]
        self._recovery_index += 1
        self.counters["recoveries"] += 1
        log.warning("navigator: no progress for %.0f s; recovery %d/%d: %s", self.p.progress_window_s,
                    self._recovery_index, total, step)
        self._recovery = {"step": step, "t0": now, "yaw": pose.yaw, "turned": 0.0, "x": pose.x, "y": pose.y}
        clear = False
        if step == "clear":
            clear = True
            self._finish_recovery(now, pose)
            self._request_plan(now, pose, view, "recovery: cleared local layer")
        elif step == "replan":
            self._finish_recovery(now, pose)
            self._request_plan(now, pose, view, "recovery: replan")
        elif step == "backup" and not self._space_behind(pose, view):
            log.info("navigator: no room to back up; skipping")
            self._finish_recovery(now, pose)
        self.status = Status.RECOVERING
        return NavCommand(ZERO_TWIST, self.status, f"recovery: {step}", clear_local_layer=clear)

    def _finish_recovery(self, now: float, pose: Pose2D) -> None:
        self._recovery = None
        self.progress.reset(now, pose.x, pose.y)

    def _space_behind(self, pose: Pose2D, view: WorldView) -> bool:
        d = np.linspace(0.05, self.p.backup_distance_m + 0.05, 8)
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        pts = np.stack([pose.x - c * d, pose.y - s * d], axis=-1)
        return bool(np.all(view.field.distance_at(pts) > self.footprint_radius_m + 0.02))

    def _run_recovery(self, now: float, pose: Pose2D, view: WorldView) -> NavCommand:
        r = self._recovery
        self.status = Status.RECOVERING
        if now - r["t0"] > 15.0:  # a behaviour that cannot complete is abandoned
            self._finish_recovery(now, pose)
            return NavCommand(ZERO_TWIST, self.status, "recovery timed out")
        if r["step"] == "rotate":
            r["turned"] += abs(wrap_angle(pose.yaw - r["yaw"]))
            r["yaw"] = pose.yaw
            if r["turned"] >= self.p.rotate_recovery_rad:
                self._finish_recovery(now, pose)
                self._request_plan(now, pose, view, "recovery: rotated")
                return NavCommand(ZERO_TWIST, self.status, "recovery: rotate done")
            return NavCommand(Twist2D(0.0, 0.0, 0.8 * self.limits.max_wz_radps), self.status, "recovery: rotate")
        if r["step"] == "backup":
            if math.hypot(pose.x - r["x"], pose.y - r["y"]) >= self.p.backup_distance_m:
                self._finish_recovery(now, pose)
                self._request_plan(now, pose, view, "recovery: backed up")
                return NavCommand(ZERO_TWIST, self.status, "recovery: backup done")
            return NavCommand(Twist2D(max(-0.1, self.limits.min_vx_mps), 0.0, 0.0), self.status, "recovery: backup")
        self._finish_recovery(now, pose)
        return NavCommand(ZERO_TWIST, self.status, "")
