"""The navigator's behaviours: small state machines, each a class with one ``step``.

A behaviour is stepped once per control cycle with the pose estimate and the perceived world and
answers a :class:`BehaviourResult`: still running (with the twist to drive this cycle), succeeded
or failed. A result may also ask the navigator to clear perception's local obstacle layer and to
request a new global plan; the behaviour never talks to perception or the planner itself.

- :class:`ClearLayerAndReplan`, :class:`Replan`: one cycle, then succeeded.
- :class:`Spin`: turn in place until it has turned ``rotate_recovery_rad`` in total.
- :class:`BackUp`: reverse straight for ``backup_distance_m``; fails at once without room behind.
- :class:`FinalApproach`: precise holonomic P control onto the goal (position, and yaw if given).
- :class:`Wait`: hold still until a condition holds (the first path).

:class:`RecoverySequence` runs the recovery behaviours in their configured order, ``rounds``
times over, abandoning one that runs longer than ``timeout_s``. The behaviours that need the
base to settle first (spin, back up) spend their first cycle stopped, latching the pose they
measure from.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
from typing import Callable, ClassVar, Mapping, Protocol, Sequence

import numpy as np

from robotnav.core.types import ZERO_TWIST, Pose2D, Twist2D, wrap_angle
from robotnav.navigation.params import NavigationParams
from robotnav.navigation.types import Goal, MotionLimits, WorldView

log = logging.getLogger(__name__)


class BehaviourStatus(enum.Enum):
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


@dataclasses.dataclass(frozen=True)
class BehaviourResult:
    status: BehaviourStatus
    twist: Twist2D = ZERO_TWIST
    reason: str = ""
    clear_local_layer: bool = False
    replan: str = ""  # non-empty: ask the planner for a new path, for this reason

    @property
    def done(self) -> bool:
        return self.status is not BehaviourStatus.RUNNING


RUNNING, SUCCEEDED, FAILED = BehaviourStatus.RUNNING, BehaviourStatus.SUCCEEDED, BehaviourStatus.FAILED


class Behaviour(Protocol):
    name: str

    def step(self, now: float, pose: Pose2D, view: WorldView) -> BehaviourResult: ...


def at_goal(goal: Goal, pose: Pose2D, p: NavigationParams) -> bool:
    """Within the position tolerance, and the yaw tolerance if the goal has a yaw."""
    d = math.hypot(goal.x - pose.x, goal.y - pose.y)
    yaw_ok = goal.yaw is None or abs(wrap_angle(goal.yaw - pose.yaw)) <= p.yaw_goal_tolerance_rad
    return d <= p.xy_goal_tolerance_m and yaw_ok


# recovery behaviours -----------------------------------------------------------------------------
class Replan(Behaviour):
    """Ask for a new global plan (one cycle, stopped)."""

    name = "replan"
    clear_local_layer: ClassVar[bool] = False
    why = "recovery: replan"

    @classmethod
    def from_params(cls, p: NavigationParams, limits: MotionLimits, footprint_radius_m: float) -> Replan:
        return cls()

    def step(self, now: float, pose: Pose2D, view: WorldView) -> BehaviourResult:
        return BehaviourResult(SUCCEEDED, ZERO_TWIST, f"recovery: {self.name}",
                               clear_local_layer=self.clear_local_layer, replan=self.why)


class ClearLayerAndReplan(Replan):
    """Forget perception's local obstacle layer (stale or phantom obstacles), then replan."""

    name = "clear"
    clear_local_layer = True
    why = "recovery: cleared local layer"


class Spin(Behaviour):
    """Turn in place until the yaw has changed by ``target_rad`` in total, then replan."""

    name = "spin"

    def __init__(self, target_rad: float, wz_radps: float) -> None:
        self.target_rad, self.wz_radps = target_rad, wz_radps
        self._yaw: float | None = None
        self.turned_rad = 0.0

    @classmethod
    def from_params(cls, p: NavigationParams, limits: MotionLimits, footprint_radius_m: float) -> Spin:
        return cls(p.rotate_recovery_rad, p.spin_speed_fraction * limits.max_wz_radps)

    def step(self, now: float, pose: Pose2D, view: WorldView) -> BehaviourResult:
        if self._yaw is None:
            self._yaw = pose.yaw
            return BehaviourResult(RUNNING, ZERO_TWIST, "recovery: spin")
        self.turned_rad += abs(wrap_angle(pose.yaw - self._yaw))
        self._yaw = pose.yaw
        if self.turned_rad >= self.target_rad:
            return BehaviourResult(SUCCEEDED, ZERO_TWIST, "recovery: spin done", replan="recovery: rotated")
        return BehaviourResult(RUNNING, Twist2D(0.0, 0.0, self.wz_radps), "recovery: spin")


class BackUp(Behaviour):
    """Reverse straight for ``distance_m``, then replan; fails at once if there is no room behind
    (the static-and-obstacle clearance field along the way is under the footprint + margin)."""

    name = "backup"

    def __init__(self, distance_m: float, vx_mps: float, footprint_radius_m: float, clearance_m: float,
                 probe_offset_m: float, probe_points: int) -> None:
        self.distance_m, self.vx_mps = distance_m, vx_mps
        self.footprint_radius_m, self.clearance_m = footprint_radius_m, clearance_m
        self.probe_offset_m, self.probe_points = probe_offset_m, probe_points
        self._start: tuple[float, float] | None = None

    @classmethod
    def from_params(cls, p: NavigationParams, limits: MotionLimits, footprint_radius_m: float) -> BackUp:
        return cls(p.backup_distance_m, max(-p.backup_speed_mps, limits.min_vx_mps), footprint_radius_m,
                   p.backup_clearance_m, p.backup_probe_offset_m, p.backup_probe_points)

    def room_behind(self, pose: Pose2D, view: WorldView) -> bool:
        d = np.linspace(self.probe_offset_m, self.distance_m + self.probe_offset_m, self.probe_points)
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        pts = np.stack([pose.x - c * d, pose.y - s * d], axis=-1)
        return bool(np.all(view.field.distance_at(pts) > self.footprint_radius_m + self.clearance_m))

    def step(self, now: float, pose: Pose2D, view: WorldView) -> BehaviourResult:
        if self._start is None:
            if not self.room_behind(pose, view):
                return BehaviourResult(FAILED, ZERO_TWIST, "recovery: backup (no room behind)")
            self._start = (pose.x, pose.y)
            return BehaviourResult(RUNNING, ZERO_TWIST, "recovery: backup")
        if math.hypot(pose.x - self._start[0], pose.y - self._start[1]) >= self.distance_m:
            return BehaviourResult(SUCCEEDED, ZERO_TWIST, "recovery: backup done", replan="recovery: backed up")
        return BehaviourResult(RUNNING, Twist2D(self.vx_mps, 0.0, 0.0), "recovery: backup")


class RecoveryFactory(Protocol):
    def __call__(self, p: NavigationParams, limits: MotionLimits, footprint_radius_m: float) -> Behaviour: ...


RECOVERY_BEHAVIOURS: Mapping[str, RecoveryFactory] = {
    "clear": ClearLayerAndReplan.from_params,
    "spin": Spin.from_params,
    "backup": BackUp.from_params,
    "replan": Replan.from_params,
}
"""The recovery behaviours by their name in ``navigation.recovery_behaviours``."""


class RecoverySequence:
    """The recovery behaviours in order, ``rounds`` times over: each stuck episode runs the next.

    ``begin`` starts the next behaviour (the caller checks ``exhausted`` first); ``step`` runs it
    until it succeeds, fails or runs longer than ``timeout_s``; ``reset`` starts the sequence
    afresh (a new goal, or real progress since the last recovery)."""

    def __init__(self, factories: Sequence[tuple[str, Callable[[], Behaviour]]], rounds: int,
                 timeout_s: float) -> None:
        if not factories:
            raise ValueError("a recovery sequence needs at least one behaviour")
        self._factories = tuple(factories)
        self.rounds, self.timeout_s = rounds, timeout_s
        self._index = 0
        self._current: Behaviour | None = None
        self._t0 = 0.0

    @classmethod
    def from_params(cls, p: NavigationParams, limits: MotionLimits, footprint_radius_m: float) -> RecoverySequence:
        def factory(name: str) -> Callable[[], Behaviour]:
            make = RECOVERY_BEHAVIOURS[name]
            return lambda: make(p, limits, footprint_radius_m)

        return cls([(n, factory(n)) for n in p.recovery_behaviours], p.recovery_rounds, p.recovery_timeout_s)

    @property
    def total(self) -> int:
        return self.rounds * len(self._factories)

    @property
    def attempts(self) -> int:
        """Behaviours begun since the last reset."""
        return self._index

    @property
    def exhausted(self) -> bool:
        return self._index >= self.total

    @property
    def active(self) -> Behaviour | None:
        return self._current

    def reset(self) -> None:
        self._index = 0

    def cancel(self) -> None:
        self._current = None

    def begin(self, now: float) -> Behaviour:
        if self.exhausted:
            raise RuntimeError("recovery sequence exhausted")
        _, make = self._factories[self._index % len(self._factories)]
        self._index += 1
        self._current = make()
        self._t0 = now
        return self._current

    def step(self, now: float, pose: Pose2D, view: WorldView) -> BehaviourResult:
        b = self._current
        if b is None:
            raise RuntimeError("no recovery behaviour is running")
        if now - self._t0 > self.timeout_s:  # a behaviour that cannot complete is abandoned
            self._current = None
            return BehaviourResult(FAILED, ZERO_TWIST, "recovery timed out")
        res = b.step(now, pose, view)
        if res.done:
            self._current = None
        return res


# driving behaviours ------------------------------------------------------------------------------
class FinalApproach(Behaviour):
    """Precise holonomic final approach: P control on position (and on yaw if the goal has one),
    at most ``approach_speed_mps``."""

    name = "approach"

    def __init__(self, goal: Goal, p: NavigationParams, limits: MotionLimits) -> None:
        self.goal, self.p, self.limits = goal, p, limits

    def step(self, now: float, pose: Pose2D, view: WorldView) -> BehaviourResult:
        g, p = self.goal, self.p
        if at_goal(g, pose, p):
            return BehaviourResult(SUCCEEDED, ZERO_TWIST, "goal reached")
        d_goal = math.hypot(g.x - pose.x, g.y - pose.y)
        speed = min(p.approach_speed_mps, p.approach_gain_per_s * d_goal)
        bearing = math.atan2(g.y - pose.y, g.x - pose.x) - pose.yaw
        vx, vy = speed * math.cos(bearing), speed * math.sin(bearing)
        wz = 0.0
        if g.yaw is not None:
            w = self.limits.max_wz_radps
            wz = max(-w, min(w, p.approach_yaw_gain_per_s * wrap_angle(g.yaw - pose.yaw)))
        return BehaviourResult(RUNNING, Twist2D(vx, vy, wz), "final approach")


class Wait(Behaviour):
    """Hold still until ``ready()`` holds."""

    name = "wait"

    def __init__(self, ready: Callable[[], bool], reason: str) -> None:
        self.ready, self.reason = ready, reason

    def step(self, now: float, pose: Pose2D, view: WorldView) -> BehaviourResult:
        if self.ready():
            return BehaviourResult(SUCCEEDED, ZERO_TWIST)
        return BehaviourResult(RUNNING, ZERO_TWIST, self.reason)
