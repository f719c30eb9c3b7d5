"""The robot under a calibration tool's control: slow moves through the safety layer, still
periods that collect IMU samples and scans, and scan matching against the map at rest.

Every command goes through :class:`robotnav.control.safety.SafetyLayer` (limits, acceleration,
the stop zone on the raw scan, stale-data stops) at the config's loop rate, on the clock handed
in (the simulated world's clock runs faster than real time). Distances and turns are measured by
the encoders with the believed kinematics; the calibration compares them with the truth.
A safety stop during a move, a move that does not progress, or a scan match that fails ends the
calibration (:class:`CalibrationFailed`, one line naming the cause).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robotnav.calibration.errors import CalibrationFailed
from robotnav.control.kinematics import kinematics_for
from robotnav.control.safety import SafetyLayer
from robotnav.core.types import Pose2D, Twist2D
from robotnav.runtime.stack import stale_sensors


@dataclasses.dataclass(frozen=True)
class StillData:
    imu: list                 # ImuSample
    scans: list               # LaserScan


@dataclasses.dataclass(frozen=True)
class Matched:
    pose: Pose2D
    pos_std_m: float
    yaw_std_rad: float
    n: int


class Session:
    # "slowly": a third of the robot's speed limit, half its turn rate at most
    SPEED_MPS = 0.15
    SPIN_RADPS = 0.75

    def __init__(self, cfg, drivers, clock, *, stop=None, matcher=None) -> None:
        g = cfg.geometry
        self.cfg = cfg
        self.kin = kinematics_for(cfg.drive, g.wheel_radius_m, g.lx_m, g.ly_m)  # as believed
        self.cpr = g.encoder_counts_per_rev
        self.drivers = drivers
        self.clock = clock
        self.stop = stop
        self.matcher = matcher
        self.period_s = 1.0 / cfg.loop.rate_hz
        self.safety = SafetyLayer(cfg.limits, g.footprint_radius_m, cfg.safety.stop_margin_m,
                                  self.period_s, self.kin.holonomic)
        self._next = clock.now()
        self._recording = False
        self._imu: list = []
        self._scans: list = []
        self._last_scan = None
        self.speed_mps = min(self.SPEED_MPS, cfg.limits.max_vx_mps / 3)
        self.spin_radps = min(self.SPIN_RADPS, cfg.limits.max_wz_radps / 2)

    # the loop ---------------------------------------------------------------------------------
    def _tick(self, twist: Twist2D) -> tuple[bool, str]:
        if self.stop is not None and self.stop.is_set():
            raise CalibrationFailed("stopped on request before the measurement was complete: nothing written")
        d = self.drivers
        scan = d.lidar.latest_scan()
        fault = stale_sensors(d.lidar, d.motors, self.cfg.safety.scan_timeout_s, self.cfg.safety.wheel_timeout_s)
        decision = self.safety.filter(twist, scan=scan if not fault else None, inputs_fault=fault)
        d.motors.command(self.kin.inverse(decision.twist))
        self._next += self.period_s
        self.clock.sleep_until(self._next)
        samples = d.imu.read_samples()
        new = d.lidar.latest_scan()
        if self._recording:
            self._imu.extend(samples)
            if new is not None and new is not self._last_scan:
                self._scans.append(new)
        self._last_scan = new
        return decision.stopped, decision.cause

    def wait_for_sensors(self, timeout_s: float = 5.0) -> None:
        t_end = self.clock.now() + timeout_s
        while self.clock.now() < t_end:
            # no command through the safety layer yet: it would log a stale-data stop at start-up
            self.drivers.motors.stop()
            self._next += self.period_s
            self.clock.sleep_until(self._next)
            self.drivers.imu.read_samples()
            if not stale_sensors(self.drivers.lidar, self.drivers.motors, self.cfg.safety.scan_timeout_s,
                                 self.cfg.safety.wheel_timeout_s):
                return
        why = stale_sensors(self.drivers.lidar, self.drivers.motors, self.cfg.safety.scan_timeout_s,
                            self.cfg.safety.wheel_timeout_s)
        raise CalibrationFailed(f"the sensors did not start within {timeout_s:g} s: {why}")

    def still(self, seconds: float) -> StillData:
        """Hold still for ``seconds`` and return the IMU samples and scans of that time."""
        self._recording, self._imu, self._scans = True, [], []
        t_end = self.clock.now() + seconds
        try:
            while self.clock.now() < t_end - 1e-9:
                self._tick(Twist2D(0.0, 0.0, 0.0))
        finally:
            self._recording = False
        return StillData(self._imu, self._scans)

    def _wheel_angles(self) -> np.ndarray:
        st = self.drivers.motors.latest_state()
        if st is None:
            raise CalibrationFailed("no wheel state from the motor controller")
        return np.asarray(st.encoder_counts, dtype=float) * (2.0 * math.pi / self.cpr)

    def body_delta(self, a0: np.ndarray) -> np.ndarray:
        """The body displacement (dx, dy, dyaw) by the encoders since wheel angles ``a0``."""
        return self.kin.forward_array((self._wheel_angles() - a0).reshape(1, 4))[0]

    def move(self, axis: int, amount: float, record: bool = False) -> tuple[np.ndarray, StillData]:
        """Move ``amount`` (m along x (axis 0) or y (1), rad about z (2)) by the encoders, slowly,
        then come to rest. Returns the encoder displacement and the IMU samples/scans of the move."""
        speed = self.spin_radps if axis == 2 else self.speed_mps
        accel = 0.5 * (self.cfg.limits.max_alpha_radps2 if axis == 2 else
                       min(self.cfg.limits.max_ax_mps2, self.cfg.limits.max_ay_mps2))
        sign = 1.0 if amount >= 0 else -1.0
        a0 = self._wheel_angles()
        self._recording, self._imu, self._scans = record, [], []
        t0 = self.clock.now()
        limit_s = 3.0 * abs(amount) / speed + 5.0
        try:
            while True:
                done = sign * self.body_delta(a0)[axis]
                left = abs(amount) - done
                if left <= 0:
                    break
                v = sign * min(speed, math.sqrt(2.0 * accel * left) + 0.02 * speed)
                tw = [0.0, 0.0, 0.0]
                tw[axis] = v
                stopped, cause = self._tick(Twist2D(*tw))
                if stopped and self.clock.now() - t0 > 1.0:
                    raise CalibrationFailed(f"safety stop while moving: {cause}")
                if self.clock.now() - t0 > limit_s:
                    raise CalibrationFailed(f"the robot did not complete a move of {amount:g} "
                                            f"{'rad' if axis == 2 else 'm'} in {limit_s:.0f} s")
            # come to rest: zero commands until the wheels have stopped
            for _ in range(int(3.0 / self.period_s)):
                self._tick(Twist2D(0.0, 0.0, 0.0))
                st = self.drivers.motors.latest_state()
                if st is not None and np.all(np.abs(st.wheel_speeds_radps) < 1e-3):
                    break
        finally:
            self._recording = False
        data = StillData(self._imu, self._scans)
        return self.body_delta(a0), data

    # checks and scan matching -----------------------------------------------------------------
    def check_clearance(self, travel_m: float) -> None:
        """Refuse to start with anything within the footprint + stop margin + ``travel_m``."""
        scan = self.drivers.lidar.latest_scan()
        if scan is None:
            raise CalibrationFailed("no scan from the lidar")
        pts = scan.points_base()
        if not len(pts):
            return
        d = np.hypot(pts[:, 0], pts[:, 1])
        need = self.cfg.geometry.footprint_radius_m + self.cfg.safety.stop_margin_m + travel_m
        i = int(np.argmin(d))
        if d[i] < need:
            bearing = math.degrees(math.atan2(pts[i, 1], pts[i, 0]))
            raise CalibrationFailed(f"obstacle {d[i]:.2f} m from the robot's centre at {bearing:.0f} degrees, "
                                    f"within the {need:.2f} m it needs to move and rotate "
                                    f"(footprint + stop margin + --radius-m {travel_m:g}): clear the area")

    def match_still(self, prior: Pose2D, seconds: float = 0.8, searching: bool = False) -> Matched:
        """Hold still and match each scan of ``seconds`` against the map: the mean pose."""
        if self.matcher is None:
            raise CalibrationFailed("scan matching needs a map (--map)")
        scans = self.still(seconds).scans
        poses, covs, reasons = [], [], []
        p_std, y_std = (0.5, 0.5) if searching else (0.03, 0.03)
        for s in scans:
            r = self.matcher.match(s.points_base(), prior, p_std, y_std)
            if r.ok:
                poses.append(r.pose.as_array())
                covs.append(r.cov)
                prior, p_std, y_std = r.pose, 0.03, 0.03
            else:
                reasons.append(r.reason)
        if len(poses) < max(1, len(scans) // 2):
            why = max(set(reasons), key=reasons.count) if reasons else "no scans"
            raise CalibrationFailed(f"scan matching against the map failed ({why}) near "
                                    f"({prior.x:.2f}, {prior.y:.2f}, {prior.yaw:.2f}): is --initial-pose right?")
        P = np.array(poses)
        yaw = float(np.angle(np.mean(np.exp(1j * P[:, 2]))))
        dyaw = np.remainder(P[:, 2] - yaw + math.pi, 2 * math.pi) - math.pi
        n = len(P)
        C = np.mean(covs, axis=0)
        # the matcher's covariance (with its floor) over n scans, or the spread between them if larger
        pos_std = max(math.sqrt(max(C[0, 0], C[1, 1]) / n), float(np.max(P[:, :2].std(axis=0))) / math.sqrt(n))
        yaw_std = max(math.sqrt(C[2, 2] / n), float(dyaw.std()) / math.sqrt(n))
        return Matched(Pose2D(float(P[:, 0].mean()), float(P[:, 1].mean()), yaw), pos_std, yaw_std, n)

    def stop_motors(self) -> None:
        self.drivers.motors.stop()
