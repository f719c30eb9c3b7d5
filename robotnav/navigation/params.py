"""Configuration of the hybrid navigator (section ``navigation``)."""

from __future__ import annotations

import dataclasses
from typing import Literal

from robotnav.core.configschema import Invalid, param


@dataclasses.dataclass(frozen=True)
class NavigationParams:
    mode: Literal["hybrid", "astar", "improved", "dwa"] = "hybrid"
    # replanning
    planner_frequency_hz: float = param(1.0, ge=0, le=20.0, doc="periodic replans; 0 = only on triggers")
    plan_latency_s: float = param(0.1, ge=0, le=10.0, doc="simulated planning latency (deterministic sim)")
    plan_in_process: bool = param(True, doc="plan in a forked child process (no interpreter lock "
                                  "shared with the control loop); false: in a thread")
    replan_deviation_m: float = param(0.5, gt=0, le=20.0, doc="replan when farther than this from the path")
    blocked_check_m: float = param(2.5, gt=0, le=100.0, doc="how far ahead the path is checked for blockage")
    # local goal (paper Fig. 14)
    lookahead_m: float = param(1.2, gt=0, le=20.0)
    key_point_reached_m: float = param(0.35, gt=0, le=10.0)
    # path tracker of the astar/improved modes
    tracker_lookahead_m: float = param(0.4, gt=0, le=20.0)
    # goal checking and final approach
    xy_goal_tolerance_m: float = param(0.05, gt=0, le=5.0)
    yaw_goal_tolerance_rad: float = param(0.1, gt=0, le=3.1416)
    approach_radius_m: float = param(0.4, gt=0, le=10.0, doc="switch to the precise final approach inside this")
    approach_speed_mps: float = param(0.15, gt=0, le=5.0)
    # stuck detection and recovery
    progress_window_s: float = param(10.0, gt=0, le=600.0)
    progress_min_m: float = param(0.3, gt=0, le=50.0)
    recovery_rounds: int = param(2, ge=1, le=100)
    rotate_recovery_rad: float = param(6.283185307179586, gt=0, le=62.84)
    backup_distance_m: float = param(0.3, gt=0, le=5.0)
    # oscillation (flip-flop) damping
    oscillation_window_s: float = param(3.0, gt=0, le=60.0)
    oscillation_flips: int = param(4, ge=2, le=1000)
    oscillation_hold_s: float = param(1.0, gt=0, le=60.0)

    def check(self) -> None:
        if self.approach_radius_m <= self.xy_goal_tolerance_m:
            raise Invalid("approach_radius_m", f"a number > xy_goal_tolerance_m ({self.xy_goal_tolerance_m:g})",
                          self.approach_radius_m)
