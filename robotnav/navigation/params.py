"""Configuration of the hybrid navigator (section ``navigation``).

Every number the navigator, its behaviours and its mode strategies use lives here, with its unit
in its name and its bounds.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

from robotnav.core.configschema import Invalid, param

NavMode = Literal["hybrid", "astar", "improved", "dwa"]
RecoveryName = Literal["clear", "spin", "backup", "replan"]


@dataclasses.dataclass(frozen=True)
class PassingParams:
    """Section ``navigation.passing``: how the hybrid passes people head-on (:mod:`robotnav.navigation.passing`)."""

    enabled: bool = True
    lookahead_m: float = param(4.0, gt=0, le=50.0, doc="oncoming obstacles this far ahead along the path are considered")
    min_speed_mps: float = param(0.15, ge=0, le=5.0, doc="an obstacle coming towards the robot at least this fast is oncoming")
    gap_m: float = param(0.2, ge=0, le=5.0, doc="gap to leave between the footprint and a passing obstacle")
    wall_clearance_m: float = param(0.04, ge=0, le=2.0, doc="clearance beyond the footprint kept from the static map while "
                                    "keeping to one side (the field's distance to the nearest wall cell centre)")
    goal_ahead_m: float = param(1.0, gt=0, le=10.0, doc="the shifted local goal lies this far ahead along the path")
    speed_mps: float = param(0.3, gt=0, le=5.0, doc="speed cap while passing")
    wait_speed_mps: float = param(0.05, ge=0, le=5.0, doc="speed cap when the room leaves less than gap_m")
    probe_step_m: float = param(0.02, gt=0, le=1.0, doc="lateral spacing of the room probe")
    max_offset_m: float = param(1.5, gt=0, le=10.0, doc="the largest lateral offset considered")
    narrow_width_m: float = param(1.2, ge=0, le=20.0, doc="a passage narrower than this: keep to the right "
                                  "of the path (0: never)")
    narrow_probe_m: float = param(3.0, gt=0, le=20.0, doc="the passage's width is its narrowest over this much path ahead")
    narrow_goal_ahead_m: float = param(0.6, gt=0, le=20.0, doc="keeping right, the local goal lies this far ahead")
    keep_right_max_m: float = param(0.4, ge=0, le=5.0, doc="keeping right, at most this far right of the path")


@dataclasses.dataclass(frozen=True)
class NavigationParams:
    mode: NavMode = "hybrid"
    # replanning
    planner_frequency_hz: float = param(1.0, ge=0, le=20.0, doc="periodic replans; 0 = only on triggers")
    replan_min_gain_m: float = param(1.0, ge=0, le=100.0, doc="hybrid: a periodic replan replaces a clear path "
                                     "only when what is left of it is this much shorter (0: always)")
    plan_latency_s: float = param(0.1, ge=0, le=10.0, doc="simulated planning latency (deterministic sim)")
    plan_in_process: bool = param(True, doc="plan in a forked child process (no interpreter lock "
                                  "shared with the control loop); false: in a thread")
    plan_retry_s: float = param(1.0, gt=0, le=60, doc="while there is no path yet, retry the first plan this often")
    replan_deviation_m: float = param(0.5, gt=0, le=20.0, doc="replan when farther than this from the path")
    blocked_check_m: float = param(2.5, gt=0, le=100.0, doc="how far ahead the path is checked for blockage")
    blocked_check_start_m: float = param(0.2, ge=0, le=5.0, doc="the blockage check starts this far ahead of the robot")
    blocked_check_step_m: float = param(0.1, gt=0, le=1, doc="spacing of the points checked along the path")
    blocked_check_period_s: float = param(0.25, gt=0, le=10,
                                          doc="the costmap check for blockage runs this often, not every cycle")
    history_paths: int = param(8, ge=1, le=1000, doc="recent plans kept for plots (bounded memory)")
    # local goal (paper Fig. 14)
    local_goal: Literal["key_point", "lookahead"] = param(
        "key_point", doc="hybrid: the next key point of the path, however far (Fig. 14); lookahead: "
        "a key point beyond lookahead_m is replaced by the path point lookahead_m ahead")
    lookahead_m: float = param(1.2, gt=0, le=20.0, doc="local_goal lookahead (and the trackers' selector)")
    key_point_reached_m: float = param(0.35, gt=0, le=10.0)
    key_point_blend_m: float = param(0.8, ge=0, le=10.0, doc="inside this of a key point the local goal "
                                     "slides towards the next one (a rounded turn); <= key_point_reached_m: off")
    path_lookbehind_m: float = param(0.5, ge=0, le=20.0, doc="projection onto the path looks back at most this far "
                                     "behind the progress (never jump back along a looping path)")
    passing: PassingParams = dataclasses.field(default_factory=PassingParams)
    # path tracker of the astar/improved modes
    tracker_lookahead_m: float = param(0.4, gt=0, le=20.0)
    tracker_preview_m: float = param(0.6, gt=0, le=20.0, doc="corners this far ahead slow the tracker down")
    tracker_cross_track_gain_per_s: float = param(2.0, ge=0, le=50.0, doc="pull back onto the path (holonomic)")
    tracker_heading_gain_per_s: float = param(1.5, ge=0, le=50.0, doc="turn to face the path's direction (holonomic)")
    tracker_corner_speed_mps: float = param(0.12, gt=0, le=5.0, doc="speed through a right-angle corner")
    # goal checking and final approach
    xy_goal_tolerance_m: float = param(0.05, gt=0, le=5.0)
    yaw_goal_tolerance_rad: float = param(0.1, gt=0, le=3.1416)
    approach_radius_m: float = param(0.4, gt=0, le=10.0, doc="switch to the precise final approach inside this")
    approach_speed_mps: float = param(0.15, gt=0, le=5.0)
    approach_gain_per_s: float = param(1.2, gt=0, le=50.0, doc="final approach: speed = gain x distance (capped)")
    approach_yaw_gain_per_s: float = param(1.5, gt=0, le=50.0, doc="final approach: yaw rate = gain x yaw error")
    goal_decel_fraction: float = param(0.5, gt=0, le=1, doc="slow down for the goal at this fraction of "
                                       "the base's acceleration limit")
    # stuck detection and recovery
    progress_window_s: float = param(10.0, gt=0, le=600.0)
    progress_min_m: float = param(0.3, gt=0, le=50.0)
    recovery_behaviours: tuple[RecoveryName, ...] = param(("clear", "spin", "backup", "replan"),
                                                          doc="tried in this order when stuck")
    recovery_rounds: int = param(2, ge=1, le=100)
    recovery_reset_progress_m: float = param(1.0, gt=0, le=100.0, doc="this much progress along the path since the "
                                             "last recovery starts the sequence afresh")
    recovery_timeout_s: float = param(15.0, gt=0, le=600.0, doc="a recovery behaviour that has not finished by "
                                      "then is abandoned")
    rotate_recovery_rad: float = param(2 * math.pi, gt=0, le=62.84, doc="how far the spin recovery turns")
    spin_speed_fraction: float = param(0.8, gt=0, le=1, doc="spin at this fraction of max_wz_radps")
    backup_distance_m: float = param(0.3, gt=0, le=5.0)
    backup_speed_mps: float = param(0.1, gt=0, le=2.0, doc="reverse at most this fast (and no faster than min_vx_mps)")
    backup_clearance_m: float = param(0.02, ge=0, le=1.0, doc="room behind the footprint needed to back up")
    backup_probe_offset_m: float = param(0.05, ge=0, le=1.0, doc="the room behind is probed from this far behind "
                                         "the centre to this far beyond backup_distance_m")
    backup_probe_points: int = param(8, ge=2, le=100, doc="points probed behind the robot")
    # oscillation (flip-flop) damping
    oscillation_window_s: float = param(3.0, gt=0, le=60.0)
    oscillation_flips: int = param(4, ge=2, le=1000)
    oscillation_hold_s: float = param(1.0, gt=0, le=60.0)
    oscillation_deadband_mps: float = param(0.03, ge=0, le=1.0, doc="vx, vy below this have no direction")
    oscillation_deadband_radps: float = param(0.15, ge=0, le=3.0, doc="wz below this has no direction")
    oscillation_damped_fraction: float = param(0.5, ge=0, le=1, doc="magnitude kept while damping")

    def check(self) -> None:
        if self.approach_radius_m <= self.xy_goal_tolerance_m:
            raise Invalid("approach_radius_m", f"a number > xy_goal_tolerance_m ({self.xy_goal_tolerance_m:g})",
                          self.approach_radius_m)
        if not self.recovery_behaviours:
            raise Invalid("recovery_behaviours", "a list of at least one of clear, spin, backup, replan", [])
