"""One control cycle of the full stack (ARCHITECTURE.md's data flow):

    sensors → localisation (EKF) → perception (costmap, tracks) → navigation (plan, local goal,
    DWA) → safety layer → motors

The stack owns no threads of its own (drivers run theirs, the planner has its worker) and reads
time only from the ``now`` it is handed. It never sees the simulator's true pose.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import TYPE_CHECKING, Sequence

import numpy as np

from robotnav.control.safety import SafetyDecision
from robotnav.core.types import ZERO_TWIST, LaserScan, Pose2D, Twist2D
from robotnav.navigation.navigator import Goal, NavCommand, Status, WorldView

if TYPE_CHECKING:
    from robotnav.runtime.global_localisation import GlobalLocalisation

log = logging.getLogger(__name__)


def stale_sensors(lidar, motors, scan_timeout_s: float, wheel_timeout_s: float) -> str:
    """Why the robot must not move for want of fresh data (lidar, then wheel state), or ''."""
    h = lidar.health()
    if h.age_s is None or h.age_s > scan_timeout_s or not h.ok:
        age = "never" if h.age_s is None else f"{h.age_s:.2f} s ago"
        return f"lidar stale: last scan {age} ({h.status})"
    h = motors.link_health()
    if h.age_s is None or h.age_s > wheel_timeout_s or not h.ok:
        age = "never" if h.age_s is None else f"{h.age_s:.2f} s ago"
        return f"wheel state stale: last {age} ({h.status})"
    return ""


def starting_up(lidar, motors, now: float, t_start: float, scan_timeout_s: float,
                wheel_timeout_s: float) -> bool:
    """Within the first timeout after ``t_start``, before the lidar and the motor controller have
    both delivered once: holding still then is start-up, not a fault to count."""
    never = lidar.health().age_s is None or motors.link_health().age_s is None
    return never and now - t_start <= max(scan_timeout_s, wheel_timeout_s)


@dataclasses.dataclass(frozen=True)
class MissionPlan:
    """Goals visited in order, once or in a loop."""

    goals: tuple[Goal, ...]
    loop: bool = False


@dataclasses.dataclass
class CycleRecord:
    """What one cycle decided, for recorders and plots."""

    t: float
    pose: Pose2D
    command: NavCommand
    safety_cause: str
    local_goal: tuple[float, float] | None


class Stack:
    def __init__(self, *, drivers, localizer, perception, navigator, safety, kinematics,
                 mission: MissionPlan, scan_timeout_s: float, wheel_timeout_s: float,
                 static_grid, split_scan_cycles: bool = False, balance_scan_cycles: bool = False) -> None:
        self.lidar, self.imu, self.motors = drivers.lidar, drivers.imu, drivers.motors
        self.localizer = localizer
        self.perception = perception
        self.navigator = navigator
        self.safety = safety
        self.kinematics = kinematics
        self.mission = mission
        self.scan_timeout_s = scan_timeout_s
        self.wheel_timeout_s = wheel_timeout_s
        self._goal_index = -1
        self.goals_started = 0  # goals handed to the navigator (a looping mission counts on)
        self._last_scan_stamp: float | None = None
        self._last_ws_stamp: float | None = None
        self._scan: LaserScan | None = None
        self._points_map: np.ndarray | None = None
        self._imu_failed_logged = False
        self._t_start: float | None = None
        self.static_field = static_grid.distance
        self.split_scan_cycles = bool(split_scan_cycles)
        # what can wait a cycle leaves a scan's cycle (the layer's update, a periodic replan)
        self.balance_scan_cycles = bool(balance_scan_cycles)
        self._scan_cycle = False   # split: this cycle processes a scan and re-issues the command
        self._last_cmd: NavCommand | None = None
        self.last_record: CycleRecord | None = None  # only the latest: the loop runs for days
        self.current_tracks: list = []
        # manual control (teleop): while set, this twist replaces the navigator's (which is not
        # stepped: navigation is paused) and still goes through the safety layer
        self.manual_twist: Twist2D | None = None
        self.finished = False
        self.outcome = ""
        self.global_loc: GlobalLocalisation | None = None  # while the pose is being searched for
        self.global_result = ""  # how the last search ended (its description)

    # what the simulator's recorder and plots read ------------------------------------------------
    @property
    def estimated_pose(self) -> Pose2D | None:
        return self.last_record.pose if self.last_record is not None else None

    @property
    def scan(self) -> LaserScan | None:
        """The latest raw scan the stack has processed (base_link via its mount), or None."""
        return self._scan

    @property
    def planned_path(self):
        return self.navigator.path

    @property
    def scan_points_map(self) -> np.ndarray | None:
        """The latest scan's endpoints in the map frame (at the estimate), as perception used them."""
        return self._points_map

    @property
    def last_dwa(self):
        """The DWA's latest decision (a DWAResult with every candidate), or None."""
        return getattr(self.navigator.mode, "last_dwa", None)

    def figures(self) -> dict:
        """Counters of the run, for ``robotnav sim --json``."""
        loc = self.localizer.stats()
        return {"safety_stops": sum(self.safety.stop_counts().values()),
                "safety_stop_causes": self.safety.stop_counts(),
                "navigator": dict(self.navigator.counters),
                "scan_match_rejected": int(loc.get("scan_match_rejected", 0)),
                "gated_measurements": int(loc.get("gated_measurements", 0)),
                "localization_stats": loc,
                "global_localization": self.global_result,
                "perception_stats": self.perception.stats()}

    def close(self) -> None:
        self.close_global_localisation()
        self.navigator.close()

    def wait_for_workers(self, now: float) -> None:
        """Simulation only, between cycles: wait for the planner's result due at ``now`` if the
        planner is still at it (simulated time runs faster than its worker; on the robot the
        worker runs during the cycle's sleep and its poll never waits)."""
        self.navigator.wait_for_due_plan(now)

    # mission ---------------------------------------------------------------------------------
    @property
    def goal_index(self) -> int:
        """Index of the mission's current goal (-1 before the first)."""
        return self._goal_index

    def set_mission(self, mission: MissionPlan) -> None:
        """Replace the mission (the service's goals): its first goal is taken on the next cycle."""
        self.mission = mission
        self._goal_index = -1
        self.finished, self.outcome = False, ""

    def localise_globally(self, session: GlobalLocalisation) -> None:
        """Find the pose on the map (:mod:`robotnav.runtime.global_localisation`) before anything
        else: the navigator waits, the robot turns in place through the safety layer, and once the
        search has converged the EKF restarts at the pose found. A search that ends ambiguous or
        failed ends the mission (``outcome``) and leaves the pose unknown."""
        if self.global_loc is not None:
            self.global_loc.close()
        self.global_loc, self.global_result = session, ""
        self.navigator.cancel()
        if self._goal_index >= 0:
            self._goal_index -= 1  # the current goal is taken again once the pose is known

    def close_global_localisation(self) -> None:
        """Stop a search in progress (its worker thread is joined)."""
        gl, self.global_loc = self.global_loc, None
        if gl is not None:
            gl.close()

    def _global_step(self, now: float, est, new_scan: bool, scan) -> NavCommand:
        gl = self.global_loc
        assert gl is not None
        gl.on_cycle(now, est.twist, scan if new_scan else None)
        state = gl.state
        if state == "localising":
            return NavCommand(gl.twist(), Status.IDLE, "localising")
        self.global_result = gl.describe()
        pose = gl.pose_now()
        gl.close()
        self.global_loc = None
        if state == "converged" and pose is not None:
            log.info("global localisation %s", self.global_result)
            self.localizer.reset(pose, now)
            self.perception.clear_local()  # what was seen before was placed at a meaningless pose
            return NavCommand(ZERO_TWIST, Status.IDLE, "localised")
        log.warning("global localisation %s: the pose stays unknown", self.global_result)
        if self.mission.goals:
            self.finished, self.outcome = True, f"failed: global localisation {self.global_result}"
        return NavCommand(ZERO_TWIST, Status.FAILED, self.global_result)

    def cancel(self) -> None:
        """Drop the mission: the navigator goes idle (zero twist), localisation keeps running."""
        self.navigator.cancel()
        self.set_mission(MissionPlan(()))

    def _next_goal(self, now: float, pose: Pose2D) -> bool:
        self._goal_index += 1
        goals = self.mission.goals
        if self._goal_index >= len(goals):
            if not self.mission.loop or not goals:
                return False
            self._goal_index = 0
        g = goals[self._goal_index]
        self.goals_started += 1
        log.info("mission: goal %d/%d at (%.2f, %.2f)", self._goal_index + 1, len(goals), g.x, g.y)
        self.navigator.set_goal(g, now, pose)
        return True

    # the cycle ---------------------------------------------------------------------------------
    def cycle(self, now: float, stages) -> bool:
        with stages("sensors"):
            ws = self.motors.latest_state()
            imu_samples = self.imu.read_samples()
            scan = self.lidar.latest_scan()
            new_scan = scan is not None and scan.stamp != self._last_scan_stamp
            new_ws = ws is not None and ws.stamp != self._last_ws_stamp
            if self.split_scan_cycles:
                # a scan that arrives right after a scan cycle waits one cycle for the DWA's turn
                new_scan = new_scan and not self._scan_cycle
                self._scan_cycle = new_scan and self._last_cmd is not None
        with stages("localization"):
            if new_ws:
                self.localizer.on_wheel_state(ws)
                self._last_ws_stamp = ws.stamp
            for s in imu_samples:
                self.localizer.on_imu(s)
            if new_scan:
                self.localizer.on_scan(scan)
            est = self.localizer.estimate(now)
        with stages("perception"):
            if new_scan:
                out = self.perception.update(scan, est.pose, est.twist, defer_layer=self.balance_scan_cycles)
                self._scan, self._last_scan_stamp = scan, scan.stamp
                self._points_map = out.points_map
            elif self.balance_scan_cycles:
                self.perception.apply_deferred_layer()  # the last scan's, in a cycle without one
            tracks = self.perception.moving_tracks(now)
            self.current_tracks = tracks
            view = WorldView(self.static_field, self.perception.costmap, self.perception.costmap_field,
                             self._points_map,
                             [(t.position[0], t.position[1], t.velocity[0], t.velocity[1], t.radius)
                              for t in tracks], getattr(self.perception, "clearance_at", None),
                             busy=new_scan and self.balance_scan_cycles)
        with stages("navigation"):
            localising = self.global_loc is not None
            manual = self.manual_twist
            if localising:
                cmd = self._global_step(now, est, new_scan, scan)
            elif manual is not None:
                cmd = NavCommand(manual, Status.IDLE, "manual control")
            else:
                cmd = self._navigate(now, est.pose, view)
        with stages("safety"):
            if self._t_start is None:
                self._t_start = now
            # the pose means nothing while it is searched for, and manual driving needs none (the
            # stop zone is on the raw scan, in base_link): then only the sensors' freshness counts
            fault = self._input_fault(now, est, pose_needed=not localising and manual is None)
            twist = cmd.twist if localising or manual is not None or not self.finished else ZERO_TWIST
            if fault and self._starting_up(now):
                decision = SafetyDecision(ZERO_TWIST, True, "waiting for first sensor data")
            else:
                decision = self.safety.filter(twist, scan=self._scan if not fault else None, inputs_fault=fault)
        with stages("motors"):
            self.motors.command(self.kinematics.inverse(decision.twist))
        self.last_record = CycleRecord(now, est.pose, cmd, decision.cause, cmd.local_goal)
        return not self.finished

    def _navigate(self, now: float, pose: Pose2D, view: WorldView) -> NavCommand:
        if self._goal_index < 0 and not self._next_goal(now, pose):
            self.finished, self.outcome = True, "empty mission"
        if self._scan_cycle and self._last_cmd is not None:
            return self._last_cmd  # split cycles: the same twist again, the DWA's turn is next
        cmd = self.navigator.step(now, pose, self.safety.last_command, view)
        self._last_cmd = cmd
        if cmd.clear_local_layer:
            self.perception.clear_local()
        if cmd.status is Status.REACHED:
            if not self._next_goal(now, pose):
                self.finished, self.outcome = True, "reached"
        elif cmd.status is Status.FAILED:
            self.finished, self.outcome = True, f"failed: {cmd.reason}"
        return cmd

    def _starting_up(self, now: float) -> bool:
        """Within the first timeout after start, before the lidar and the motor controller have
        both delivered once: holding still then is start-up, not a fault to count."""
        t_start = now if self._t_start is None else self._t_start  # set by cycle() before the call
        return starting_up(self.lidar, self.motors, now, t_start, self.scan_timeout_s, self.wheel_timeout_s)

    def _input_fault(self, now: float, est, pose_needed: bool = True) -> str:
        stale = stale_sensors(self.lidar, self.motors, self.scan_timeout_s, self.wheel_timeout_s)
        if stale:
            return stale
        if pose_needed and not est.healthy:
            return f"localisation failed: {est.reason}"
        ih = self.imu.health()
        if not ih.ok and not self._imu_failed_logged:
            log.warning("imu unavailable (%s): continuing on wheel odometry and lidar", ih.status)
            self._imu_failed_logged = True
        elif ih.ok:
            self._imu_failed_logged = False
        return ""

    def stop_motors(self) -> None:
        """Stop the wheels now (shutdown and exception paths)."""
        try:
            self.motors.stop()
        except Exception:
            log.exception("could not stop the motors")


def goals_from(points: Sequence[Sequence[float]]) -> tuple[Goal, ...]:
    return tuple(Goal(float(p[0]), float(p[1]), float(p[2]) if len(p) > 2 else None) for p in points)

