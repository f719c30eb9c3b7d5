"""The navigation modes as strategies: what each mode plans on, when it replans, how it drives.

- ``hybrid`` (:class:`HybridMode`): improved A* on the current costmap (static map + local
  obstacle layer, the tracked moving obstacles passed for d in eqs. 3-4), replanned when the robot
  strays from the path, when the path ahead is blocked, and periodically; DWA drives to the local
  goals taken from the path's key points and avoids the tracked moving obstacles.
- ``astar`` / ``improved`` (:class:`AStarMode`, :class:`ImprovedMode`): that planner's path on the
  static map, replanned only when the robot strays from it, followed by a pure-pursuit tracker
  (no DWA; the safety layer still stops the robot). No path to the goal is final.
- ``dwa`` (:class:`DWAMode`): DWA straight at the goal, no global path (falls into local minima,
  as the paper shows).

The navigator owns the plan lifecycle (requests, results, the path and its local goals), the goal
check, stuck recovery and the final approach; a mode only answers its questions.
:data:`MODES` maps each mode's configured name to its class (wiring picks one by name).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar, Mapping

import numpy as np

from robotnav.core.types import ZERO_TWIST, Path, Pose2D, Twist2D
from robotnav.navigation.local_goal import LocalGoalSelector
from robotnav.navigation.params import NavigationParams, NavMode
from robotnav.navigation.passing import PassingPolicy
from robotnav.navigation.tracker import PurePursuit
from robotnav.navigation.types import Goal, MotionLimits, WorldView


@dataclasses.dataclass(frozen=True)
class ModeCommand:
    """What a mode drives this cycle. ``admissible`` False: the controller found no admissible
    command (the twist is zero and ``reason`` says why)."""

    twist: Twist2D
    reason: str = ""
    local_goal: tuple[float, float] | None = None
    admissible: bool = True


class Mode:
    """A navigation mode. Constructed with every collaborator a mode may need (each uses some)."""

    name: ClassVar[NavMode]
    planner: ClassVar[str | None] = None
    """The global planner it plans with (``robotnav.planning`` name); None: no global plan."""
    no_path_is_final: ClassVar[bool] = False
    """Whether the planner's NoPath before any path was found fails the goal (else: retried)."""

    def __init__(self, params: NavigationParams, *, controller: Any, limits: MotionLimits,
                 holonomic: bool, footprint_radius_m: float) -> None:
        self.p = params
        self.controller = controller
        self.limits = limits
        self.holonomic = holonomic
        self.footprint_radius_m = footprint_radius_m
        self.last_dwa: Any = None  # the latest DWAResult, for animations (only the latest: bounded)

    @property
    def plans(self) -> bool:
        return self.planner is not None

    def planning_grid(self, static_grid: Any, view: WorldView) -> Any:
        return static_grid

    def planner_obstacles(self, view: WorldView) -> tuple[tuple[float, float, float], ...]:
        """Obstacles (x, y, radius_m) handed to the planner (eqs. 3-4's d)."""
        return ()

    def replan_reason(self, now: float, pose: Pose2D, selector: LocalGoalSelector, last_plan_t: float,
                      view: WorldView) -> str | None:
        """Why to ask for a new plan now (the navigator asks while it has a path and none is being
        planned), or None."""
        if selector.distance_from_path((pose.x, pose.y)) > self.p.replan_deviation_m:
            return "strayed from the path"
        return None

    def keeps_path(self, why: str, current: LocalGoalSelector, new: LocalGoalSelector, xy: tuple[float, float],
                   view: WorldView) -> bool:
        """Whether a plan requested for ``why`` is dropped and the ``current`` path kept (both
        selectors already updated at the robot's ``xy``)."""
        return False

    def new_goal(self) -> None:
        """A new goal: forget the last path's followers."""

    def on_path(self, path: Path) -> None:
        """A new path has been applied."""

    def drive(self, now: float, pose: Pose2D, velocity: Twist2D, view: WorldView, goal: Goal,
              selector: LocalGoalSelector | None, speed_limit_mps: float) -> ModeCommand:
        """The command to follow the path (``selector`` is None only in a mode that does not plan)."""
        raise NotImplementedError

    def _dwa(self, pose: Pose2D, velocity: Twist2D, view: WorldView, local: np.ndarray,
             speed_limit_mps: float) -> ModeCommand:
        res = self.controller.compute(pose, velocity, local, static_field=view.static_field,
                                      scan_points_xy=view.scan_points_xy,
                                      dynamic_obstacles=view.moving_obstacles,
                                      speed_limit_mps=speed_limit_mps)
        self.last_dwa = res
        lg = (float(local[0]), float(local[1]))
        if not res.ok:
            return ModeCommand(ZERO_TWIST, res.reason, lg, admissible=False)
        return ModeCommand(res.twist, "", lg)


class HybridMode(Mode):
    name = "hybrid"
    planner = "improved"

    def __init__(self, params: NavigationParams, *, controller: Any, limits: MotionLimits,
                 holonomic: bool, footprint_radius_m: float) -> None:
        super().__init__(params, controller=controller, limits=limits, holonomic=holonomic,
                         footprint_radius_m=footprint_radius_m)
        self._last_blocked_check_t = -math.inf
        self.passing = PassingPolicy(params.passing, footprint_radius_m)

    def new_goal(self) -> None:
        reset = getattr(self.controller, "reset", None)
        if reset is not None:
            reset()  # the previous goal's last command is no reference for DWA's smooth term

    def planning_grid(self, static_grid: Any, view: WorldView) -> Any:
        return view.costmap

    def planner_obstacles(self, view: WorldView) -> tuple[tuple[float, float, float], ...]:
        return tuple((o[0], o[1], o[-1]) for o in view.moving_obstacles)

    def replan_reason(self, now: float, pose: Pose2D, selector: LocalGoalSelector, last_plan_t: float,
                      view: WorldView) -> str | None:
        p = self.p
        why = super().replan_reason(now, pose, selector, last_plan_t, view)
        if why is not None:
            return why
        if now - self._last_blocked_check_t >= p.blocked_check_period_s:
            self._last_blocked_check_t = now
            if self.path_blocked(selector, view):
                return "path blocked"
        if p.planner_frequency_hz > 0 and now - last_plan_t >= 1.0 / p.planner_frequency_hz:
            return "periodic"
        return None

    def keeps_path(self, why: str, current: LocalGoalSelector, new: LocalGoalSelector, xy: tuple[float, float],
                   view: WorldView) -> bool:
        """Hysteresis on periodic replans: the current path is kept unless the new one is
        ``replan_min_gain_m`` shorter from where the robot is, or the current one is blocked.

        Each plan starts where the robot was, so its key points differ a little from the last
        one's even when nothing changed; applied every second, each new set of local goals bends
        the driven path (a turning point per change). A replan for a reason (strayed, blocked)
        is always applied, and so is a periodic one while the robot is off its path by more than
        ``key_point_reached_m`` (after a dodge): the current path's remaining length is measured
        to its nearest point in a straight line, which may lie across a wall."""
        gain = self.p.replan_min_gain_m
        if why != "periodic" or gain <= 0 or self.path_blocked(current, view):
            return False
        if current.distance_from_path(xy) > self.p.key_point_reached_m:
            return False
        return new.remaining_m(xy) > current.remaining_m(xy) - gain

    def path_blocked(self, selector: LocalGoalSelector, view: WorldView) -> bool:
        """Whether the costmap's clearance is under the footprint anywhere on the path from
        ``blocked_check_start_m`` to ``blocked_check_m`` ahead of the robot's progress."""
        p = self.p
        s0 = selector.progress_m()
        s = np.arange(s0 + p.blocked_check_start_m, s0 + p.blocked_check_m, p.blocked_check_step_m)
        if not len(s):
            return False
        pts = selector.points_at(s)
        return bool(np.any(view.clearance_at(pts) < self.footprint_radius_m))

    def drive(self, now: float, pose: Pose2D, velocity: Twist2D, view: WorldView, goal: Goal,
              selector: LocalGoalSelector | None, speed_limit_mps: float) -> ModeCommand:
        if selector is None:
            raise RuntimeError("hybrid mode drives along a path")
        xy = np.array([pose.x, pose.y])
        local = selector.update(xy)
        d = self.passing.adjust(xy, selector, local, speed_limit_mps, view.moving_obstacles, view.static_field)
        cmd = self._dwa(pose, velocity, view, d.local_goal, d.speed_limit_mps)
        if d.passing and cmd.admissible:
            why = "keeping to one side for an oncoming obstacle" if d.room_ok else "pulled over for an oncoming obstacle"
            return dataclasses.replace(cmd, reason=why)
        return cmd


class PathTrackingMode(Mode):
    """A global path on the static map, followed by pure pursuit (no DWA)."""

    no_path_is_final = True

    def __init__(self, params: NavigationParams, *, controller: Any, limits: MotionLimits,
                 holonomic: bool, footprint_radius_m: float) -> None:
        super().__init__(params, controller=controller, limits=limits, holonomic=holonomic,
                         footprint_radius_m=footprint_radius_m)
        self.tracker: PurePursuit | None = None

    def new_goal(self) -> None:
        self.tracker = None

    def on_path(self, path: Path) -> None:
        p = self.p
        self.tracker = PurePursuit(
            LocalGoalSelector(path, p.lookahead_m, p.key_point_reached_m, p.path_lookbehind_m),
            p.tracker_lookahead_m, self.limits.max_vx_mps, self.limits.max_wz_radps, self.holonomic,
            preview_m=p.tracker_preview_m, cross_track_gain_per_s=p.tracker_cross_track_gain_per_s,
            heading_gain_per_s=p.tracker_heading_gain_per_s, corner_speed_mps=p.tracker_corner_speed_mps)

    def drive(self, now: float, pose: Pose2D, velocity: Twist2D, view: WorldView, goal: Goal,
              selector: LocalGoalSelector | None, speed_limit_mps: float) -> ModeCommand:
        if self.tracker is None:
            raise RuntimeError(f"{self.name} mode drives along a path")
        return ModeCommand(self.tracker.command(pose, speed_limit_mps))


class AStarMode(PathTrackingMode):
    name = "astar"
    planner = "astar"


class ImprovedMode(PathTrackingMode):
    name = "improved"
    planner = "improved"


class DWAMode(Mode):
    name = "dwa"
    planner = None

    def drive(self, now: float, pose: Pose2D, velocity: Twist2D, view: WorldView, goal: Goal,
              selector: LocalGoalSelector | None, speed_limit_mps: float) -> ModeCommand:
        return self._dwa(pose, velocity, view, np.array([goal.x, goal.y]), speed_limit_mps)


MODES: Mapping[str, type[Mode]] = {m.name: m for m in (HybridMode, AStarMode, ImprovedMode, DWAMode)}
"""The modes by their name in ``navigation.mode``."""
