"""One control cycle while mapping: the stack of ``robotnav run`` with the map built as it goes.

    sensors → odometry + gyro (EKF, odometry frame) → mapper (scan-to-map match, keyframes, loop
    closure; the pose in the map frame) → navigation on the map so far (A* worker, DWA) → safety →
    motors

The EKF runs without a static map (it cannot match scans against a map that does not exist yet);
the mapper's correction ``map_from_odom`` carries its pose into the map frame. Unknown cells are
free to plan through; what is seen occupied is avoided, and DWA sees the raw scan points. It never
sees the simulator's truth: the harness's context holds the world's map, which is not read here.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from robotnav.control.safety import SafetyDecision
from robotnav.core.types import ZERO_TWIST, LaserScan, Pose2D, Twist2D
from robotnav.mapping import Mapper, MappingParams
from robotnav.navigation.navigator import NavCommand, Status, WorldView
from robotnav.perception.scan_points import BeamTrig, arc_deltas, scan_to_points
from robotnav.runtime.stack import CycleRecord, MissionPlan, stale_sensors, starting_up

log = logging.getLogger(__name__)

COSTMAP_PERIOD_S = 1.0  # the planning map is rebuilt (crop + distance transform) at most this often


def _back(pose: Pose2D, twist, dt: float) -> Pose2D:
    """``pose`` moved along its constant body ``twist`` for ``dt`` seconds (negative: back)."""
    dx, dy, dth = (float(v) for v in arc_deltas(twist, np.array(dt)))
    return pose.compose(Pose2D(dx, dy, dth))


class MappingStack:
    def __init__(self, *, drivers, localizer, navigator, safety, kinematics, mission: MissionPlan,
                 mapper: Mapper, scan_timeout_s: float, wheel_timeout_s: float,
                 free_clear_m: float, passive: bool = False) -> None:
        self.lidar, self.imu, self.motors = drivers.lidar, drivers.imu, drivers.motors
        self.localizer, self.navigator, self.safety = localizer, navigator, safety
        self.kinematics, self.mission, self.mapper = kinematics, mission, mapper
        self.scan_timeout_s, self.wheel_timeout_s = scan_timeout_s, wheel_timeout_s
        self.free_clear_m = free_clear_m
        self.passive = passive  # map only: the robot is driven by someone else (a recording, a person)
        # teleop (robotnav map --teleop): while passive, this twist goes through the safety layer
        self.manual_twist: Twist2D | None = None
        self.last_record: CycleRecord | None = None
        self._goal_index = -1
        self._last_scan_stamp: float | None = None
        self._last_ws_stamp: float | None = None
        self._scan: LaserScan | None = None
        self._points_map: np.ndarray | None = None
        self._trig = BeamTrig()
        self._costmap = mapper.costmap(np.array([[mapper.initial_pose.x, mapper.initial_pose.y]]))
        self._costmap_t = -math.inf
        self._costmap_kf = -1
        self._t_start: float | None = None
        self.pose = mapper.initial_pose
        self.scans_used = 0
        self.finished = False
        self.outcome = ""

    @property
    def estimated_pose(self) -> Pose2D:
        return self.pose

    @property
    def planned_path(self):
        return self.navigator.path

    def figures(self) -> dict:
        return {"mapping": self.mapper.stats().as_dict(), "navigator": dict(self.navigator.counters),
                "safety_stop_causes": self.safety.stop_counts()}

    def close(self) -> None:
        self.pose = self.mapper.close().compose(self.pose)  # a loop closure still on the worker
        self.navigator.close()

    def stop_motors(self) -> None:
        try:
            self.motors.stop()
        except Exception:
            log.exception("could not stop the motors")

    # ----------------------------------------------------------------------------------------
    def _next_goal(self, now: float) -> bool:
        self._goal_index += 1
        goals = self.mission.goals
        if self._goal_index >= len(goals):
            return False
        g = goals[self._goal_index]
        log.info("mapping: waypoint %d/%d at (%.2f, %.2f)", self._goal_index + 1, len(goals), g.x, g.y)
        self.navigator.set_goal(g, now, self.pose)
        return True

    def _map_scan(self, scan: LaserScan, est) -> None:
        pts = scan_to_points(scan, Pose2D(), est.twist, beam_trig=self._trig)
        odom_at_scan = _back(est.pose, est.twist, pts.t_ref - est.stamp)
        free = np.zeros((0, 2))
        if self.free_clear_m > 0:
            r = scan.ranges
            with np.errstate(invalid="ignore"):
                none = np.isinf(r) & (r > 0)       # no return within range: free along the beam
            if none.any():
                a = scan.angles[none]
                d = min(self.free_clear_m, scan.range_max)
                free = scan.mount.transform_points(np.stack([d * np.cos(a), d * np.sin(a)], axis=-1))
        sensor = np.array([scan.mount.x, scan.mount.y])
        self.mapper.add_scan(pts.points_base, free, sensor, odom_at_scan)
        self.scans_used += 1

    def _refresh_costmap(self, now: float) -> None:
        kf = len(self.mapper.keyframes)
        if kf == self._costmap_kf or now - self._costmap_t < COSTMAP_PERIOD_S:
            return
        goals = [(g.x, g.y) for g in self.mission.goals]
        extra = np.array([[self.pose.x, self.pose.y], *goals], dtype=float)
        self._costmap = self.mapper.costmap(extra)
        self._costmap_t, self._costmap_kf = now, kf

    def cycle(self, now: float, stages) -> bool:
        with stages("sensors"):
            ws = self.motors.latest_state()
            imu_samples = self.imu.read_samples()
            scan = self.lidar.latest_scan()
            new_scan = scan is not None and scan.stamp != self._last_scan_stamp
            new_ws = ws is not None and ws.stamp != self._last_ws_stamp
        with stages("localization"):
            if new_ws:
                self.localizer.on_wheel_state(ws)
                self._last_ws_stamp = ws.stamp
            for s in imu_samples:
                self.localizer.on_imu(s)
            est = self.localizer.estimate(now)
        with stages("mapping"):
            if new_scan:
                self._map_scan(scan, est)
                self._scan, self._last_scan_stamp = scan, scan.stamp
            self.pose = self.mapper.pose_from_odom(est.pose)
            if self._scan is not None and new_scan:
                self._points_map = self.pose.transform_points(self._scan.points_base())
            self._refresh_costmap(now)
            cm = self._costmap
            view = WorldView(cm.distance, lambda: cm, lambda: cm.distance, self._points_map, [])
        with stages("navigation"):
            if not self.passive and self._goal_index < 0 and self.scans_used and not self._next_goal(now):
                self.finished, self.outcome = True, "empty mission"
            if self.passive:
                twist = self.manual_twist or ZERO_TWIST
            elif self._goal_index >= 0 and not self.finished:
                cmd = self.navigator.step(now, self.pose, self.safety.last_command, view)
                if cmd.status is Status.REACHED:
                    if not self._next_goal(now):
                        self.finished, self.outcome = True, "reached"
                elif cmd.status is Status.FAILED:
                    self.finished, self.outcome = True, f"failed: {cmd.reason}"
                twist = cmd.twist
            else:
                twist = ZERO_TWIST   # waiting for the first scan: it starts the map
        with stages("safety"):
            if self._t_start is None:
                self._t_start = now
            fault = self._input_fault(est)
            if self.finished:
                twist = ZERO_TWIST
            if fault and self._starting_up(now):
                decision = SafetyDecision(ZERO_TWIST, True, "waiting for first sensor data")
            else:
                decision = self.safety.filter(twist, scan=self._scan if not fault else None, inputs_fault=fault)
        with stages("motors"):
            self.motors.command(self.kinematics.inverse(decision.twist))
        self.last_record = CycleRecord(now, self.pose, NavCommand(twist, Status.IDLE), decision.cause, None)
        return not self.finished

    @property
    def scan(self) -> LaserScan | None:
        """The latest scan mapped (teleop's nearest obstacle)."""
        return self._scan

    def _starting_up(self, now: float) -> bool:
        return self._t_start is not None and starting_up(self.lidar, self.motors, now, self._t_start,
                                                         self.scan_timeout_s, self.wheel_timeout_s)

    def _input_fault(self, est) -> str:
        stale = stale_sensors(self.lidar, self.motors, self.scan_timeout_s, self.wheel_timeout_s)
        if stale:
            return stale
        if not est.healthy:
            return f"odometry failed: {est.reason}"
        return ""


def build_mapping_stack(cfg, drivers, *, initial_pose: Pose2D, t0: float, mission: MissionPlan,
                        params: MappingParams | None = None, deterministic: bool,
                        passive: bool = False) -> MappingStack:
    """The mapping stack from the configuration (the same parts as ``wiring.build_stack``)."""
    from robotnav.control.dwa import DWAController
    from robotnav.control.kinematics import kinematics_for
    from robotnav.control.safety import SafetyLayer
    from robotnav.localization import Localizer
    from robotnav.navigation.modes import HybridMode
    from robotnav.navigation.navigator import Navigator
    from robotnav.runtime.wiring import make_plan_fn

    params = params or MappingParams()
    g = cfg.geometry
    period = 1.0 / cfg.loop.rate_hz
    kin = kinematics_for(cfg.drive, g.wheel_radius_m, g.lx_m, g.ly_m)
    # odometry and gyro only: no map to match against yet; its uncertainty grows without bound
    # while the mapper keeps the map-frame pose, so its health limits are the mapper's business
    loc_params = dataclasses.replace(cfg.localization, scan_matching=False, max_position_std_m=1e3,
                                     max_yaw_std_rad=1e3)
    localizer = Localizer(loc_params, kin, None, initial_pose, t0, g.encoder_counts_per_rev)
    mapper = Mapper(params, initial_pose, cfg.localization.scan_match)
    nav_params = dataclasses.replace(cfg.navigation, mode="hybrid")
    dwa = DWAController(cfg.dwa, cfg.limits, kin, g.footprint_radius_m, period)
    strategy = HybridMode(nav_params, controller=dwa, limits=cfg.limits, holonomic=kin.holonomic,
                          footprint_radius_m=g.footprint_radius_m)
    navigator = Navigator(nav_params, mode=strategy, plan_fn=make_plan_fn(cfg, "improved"),
                          static_grid=mapper.costmap(np.array([[initial_pose.x, initial_pose.y]])),
                          limits=cfg.limits, footprint_radius_m=g.footprint_radius_m,
                          holonomic=kin.holonomic, deterministic=deterministic)
    safety = SafetyLayer(cfg.limits, g.footprint_radius_m, cfg.safety.stop_margin_m, period, kin.holonomic)
    return MappingStack(drivers=drivers, localizer=localizer, navigator=navigator, safety=safety,
                        kinematics=kin, mission=mission, mapper=mapper,
                        scan_timeout_s=cfg.safety.scan_timeout_s, wheel_timeout_s=cfg.safety.wheel_timeout_s,
                        free_clear_m=params.free_clear_m, passive=passive)
