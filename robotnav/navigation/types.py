"""What the navigator is handed and hands back: goals, the perceived world, commands."""

from __future__ import annotations

import dataclasses
import enum
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from robotnav.core.types import Twist2D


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

    def __init__(self, static_field: Any, costmap_fn: Callable[[], Any], field_fn: Callable[[], Any],
                 scan_points_xy: np.ndarray | None, moving_obstacles: Sequence[tuple],
                 clearance_fn: Callable[[np.ndarray], np.ndarray] | None = None, busy: bool = False) -> None:
        self.static_field = static_field
        self._costmap_fn, self._field_fn = costmap_fn, field_fn
        self._clearance_fn = clearance_fn  # the field's lookup at points, without the field if it can
        self.scan_points_xy = scan_points_xy
        self.moving_obstacles = moving_obstacles  # (x, y, vx, vy, radius_m), predicted to now
        # a busy cycle (it processed a new scan): the navigator leaves a periodic replan for the next
        self.busy = busy

    @classmethod
    def fixed(cls, costmap: Any, scan_points_xy: np.ndarray | None = None,
              moving_obstacles: Sequence[tuple] = ()) -> WorldView:
        """A view of an unchanging costmap (tests, tools)."""
        return cls(costmap.distance, lambda: costmap, lambda: costmap.distance, scan_points_xy,
                   moving_obstacles)

    @property
    def costmap(self) -> Any:
        return self._costmap_fn()

    @property
    def field(self) -> Any:
        return self._field_fn()

    def clearance_at(self, xy: np.ndarray) -> np.ndarray:
        """``field.distance_at(xy)``: the costmap's clearance at points (N, 2)."""
        if self._clearance_fn is not None:
            return self._clearance_fn(xy)
        return self.field.distance_at(xy)


@dataclasses.dataclass(frozen=True)
class NavCommand:
    twist: Twist2D
    status: Status
    reason: str = ""
    local_goal: tuple[float, float] | None = None
    clear_local_layer: bool = False


PlanFn = Callable[[Any, tuple[float, float], tuple[float, float], Sequence[tuple]], Any]
"""plan_fn(grid, start_xy, goal_xy, dynamic_obstacles) -> result with ``.path`` (Path)."""


class MotionLimits(Protocol):
    """The base's velocity and acceleration limits the navigator reads (``limits`` in the config)."""

    @property
    def max_vx_mps(self) -> float: ...
    @property
    def min_vx_mps(self) -> float: ...
    @property
    def max_wz_radps(self) -> float: ...
    @property
    def max_ax_mps2(self) -> float: ...
    @property
    def max_ay_mps2(self) -> float: ...
