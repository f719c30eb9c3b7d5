"""Configuration of the hybrid navigator (section ``navigation``)."""

from __future__ import annotations

import dataclasses
from typing import Literal

from robotnav.configschema import param


@dataclasses.dataclass(frozen=True)
class NavigationParams:
    mode: Literal["hybrid", "astar", "improved", "dwa"] = "hybrid"
    planner_frequency_hz: float = param(1.0, ge=0)
    lookahead_m: float = param(1.0, gt=0)
    xy_goal_tolerance_m: float = param(0.05, gt=0)
    yaw_goal_tolerance_rad: float = param(0.1, gt=0)
