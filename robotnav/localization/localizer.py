"""The localiser the control loop calls: sensors in, a trusted (or flagged) pose estimate out.

Time. The filter predicts to each measurement's own stamp. Every fused measurement is kept for
``history_s`` together with the filter state right after it. A measurement older than the newest
one but inside that window is handled by re-filtering: the state is restored to the snapshot just
before its stamp, it is fused there, and the later measurements are fused again in stamp order
(the same measurement values and gate decisions, nothing recounted). This is exact; predicting
backwards is not (the process noise does not run in reverse). Older than the window: dropped and
counted. Scans are matched once, against the prior at the scan's mid-revolution time (usually a
re-filter, as a scan arrives after its revolution ends), and the match is what is replayed.

Bad input never reaches the state: non-finite or implausible values, non-finite or far-future
stamps are counted and skipped; a measurement the Mahalanobis gate rejects is counted; if an
update still produces a non-finite state or a singular innovation the previous state is restored
and counted. ``estimate().healthy`` is False with a reason when the wheels have been silent for
``odom_timeout_s``, the uncertainty exceeds its limits, or (with scan matching on) no scan has
matched for ``scan_match_timeout_s``.

Not thread-safe by design of the callers (one control loop), but guarded by a lock anyway so a
driver thread may call ``on_*`` directly.
"""

from __future__ import annotations

import bisect
import math
import threading
from dataclasses import dataclass

import numpy as np
from scipy.special import chdtri

from robotnav.localization.ekf import (
    BG,
    GYRO,
    N_STATE,
    ODOM,
    POSE,
    VX,
    VY,
    WZ,
    YAW,
    YAW_ONLY,
    LinearModel,
    MecanumEKF,
    ProcessNoise,
    process_noise,
    propagate,
)
from robotnav.localization.magnetometer import MagCalibration
from robotnav.localization.odometry import OdomReject, WheelOdometry
from robotnav.localization.params import LocalizationParams
from robotnav.localization.scanmatch import MatchResult, ScanMatcher
from robotnav.maps.grid import OccupancyGrid
from robotnav.types import ImuSample, LaserScan, Pose2D, Twist2D, WheelState


@dataclass(frozen=True, eq=False)
class Estimate:
    pose: Pose2D
    twist: Twist2D
    cov: np.ndarray          # (7, 7) over x, y, yaw, vx, vy, wz, gyro bias
    stamp: float
    healthy: bool
    reason: str = ""
    gyro_bias_radps: float = 0.0

    @property
    def position_std_m(self) -> float:
        return float(math.sqrt(max(np.linalg.eigvalsh(self.cov[:2, :2])[-1], 0.0)))

    @property
    def yaw_std_rad(self) -> float:
        return float(math.sqrt(max(self.cov[YAW, YAW], 0.0)))


class _Record:
    """One fused (or gated) measurement in the re-filter window, and the state right after it."""

    __slots__ = ("t", "kind", "z", "R", "model", "rel_std", "force", "inflate", "x", "P")

    def __init__(self, t: float, kind: str, z: np.ndarray, R: np.ndarray, model: LinearModel) -> None:
        self.t, self.kind, self.z, self.R, self.model = t, kind, z, R, model
        self.rel_std: float | None = None  # R is then stds (base) + rel_std * |state twist|
        self.force = False
        self.inflate: np.ndarray | None = None
        self.x = self.P = None


_COUNTERS = (
    "odom_fused", "gyro_fused", "mag_fused", "pose_fused", "scan_match_accepted",
    "scan_match_rejected", "scan_match_searches", "scan_relocalized", "scans_skipped",
    "gated_measurements", "forced_after_gating", "dropped_old", "rejected_nonfinite",
    "rejected_implausible", "rejected_bad_stamp", "time_jumps_accepted", "out_of_order",
    "replayed", "numerical_failures", "odom_gaps", "odom_out_of_order", "mag_uncalibrated",
    "mag_rejected", "duplicates",
)


class Localizer:
    def __init__(self, params: LocalizationParams, kinematics, static_grid: OccupancyGrid | None,
                 initial_pose: Pose2D, t0: float, counts_per_rev: int) -> None:
        self.params = p = params
        self._lock = threading.Lock()
        noise = ProcessNoise(p.accel_std_mps2, p.alpha_std_radps2,
                             p.gyro_bias_walk_radps if p.estimate_gyro_bias else 0.0,
                             p.pose_walk_m, p.yaw_walk_rad)
        self._noise = noise
        self._ekf = MecanumEKF(noise)
        self._odom = WheelOdometry(kinematics, counts_per_rev, p.encoder_wrap_counts,
                                   p.max_odom_interval_s, p.max_speed_mps, p.max_yaw_rate_radps)
        self._matcher = ScanMatcher(static_grid, p.scan_match) if (p.scan_matching and static_grid is not None) else None
        self._mag_cal = MagCalibration.from_params(p.magnetometer)
        self._gate = {d: float(chdtri(d, 1.0 - p.gate_probability)) for d in (1, 2, 3)}  # chi-square quantiles
        self._gyro_R = np.array([[p.gyro_z_std_radps ** 2]])
        self._mag_R = np.array([[p.magnetometer.yaw_std_rad ** 2]])
        self._odom_base = np.array([p.odom_std_vx_mps, p.odom_std_vy_mps, p.odom_std_wz_radps])
        self._counts = dict.fromkeys(_COUNTERS, 0)
        self._reasons: dict[str, int] = {}
        self._gated_by_kind: dict[str, int] = {}
        self.last_match: MatchResult | None = None
        self._last_imu_stamp = self._last_scan_stamp = math.nan
        self._reset_locked(initial_pose, float(t0), bias=0.0)

    # public API -------------------------------------------------------------------------------
    def reset(self, pose: Pose2D, t: float) -> None:
        """Restart at ``pose`` (initial uncertainty, zero twist) at time ``t``; keeps the gyro bias."""
        with self._lock:
            b = float(self._ekf.x[BG])
            self._reset_locked(pose, float(t), bias=b if math.isfinite(b) else 0.0)

    def set_mag_calibration(self, cal: MagCalibration | None) -> None:
        """Install (or remove) a magnetometer calibration; the magnetometer is used only with one."""
        with self._lock:
            self._mag_cal = cal

    def on_wheel_state(self, ws: WheelState) -> None:
        with self._lock:
            out = self._odom.update(ws)
            if isinstance(out, OdomReject):
                if out.reason == "first":
                    self._last_odom_t = max(self._last_odom_t, float(ws.stamp))
                else:
                    key = {"nonfinite": "rejected_nonfinite", "implausible": "rejected_implausible",
                           "gap": "odom_gaps", "out_of_order": "odom_out_of_order",
                           "duplicate": "duplicates"}[out.reason]
                    self._counts[key] += 1
                    if out.reason == "gap":
                        self._last_odom_t = max(self._last_odom_t, float(ws.stamp))
                return
            z = out.twist
            if self.params.standstill_s and out.still_s >= self.params.standstill_s:
                std = np.maximum(0.5 * self._odom.standstill_bound(out.still_s), 1e-4)
                R, rel = np.diag(std * std), None
            else:
                # slip noise grows with speed: scaled at fusion time by the filter's speed, not the
                # measured one (a measurement-dependent weight biases towards small readings)
                R, rel = self._odom_base, self.params.odom_rel_std
            if self._ingest(out.stamp, "odom", z, R, ODOM, rel_std=rel) is not None:
                self._last_odom_t = max(self._last_odom_t, float(ws.stamp))

    def on_imu(self, sample: ImuSample) -> None:
        with self._lock:
            p = self.params
            g = float(sample.gyro[2])
            if sample.stamp == self._last_imu_stamp:
                self._counts["duplicates"] += 1  # the same sample read twice
                return
            self._last_imu_stamp = sample.stamp
            if not (math.isfinite(g) and math.isfinite(sample.stamp)):
                self._counts["rejected_nonfinite"] += 1
            elif abs(g) > p.max_yaw_rate_radps:
                self._counts["rejected_implausible"] += 1
            else:
                self._ingest(float(sample.stamp), "gyro", np.array([g]), self._gyro_R, GYRO)
            if p.use_magnetometer and sample.mag is not None:
                if self._mag_cal is None:
                    self._counts["mag_uncalibrated"] += 1
                    return
                yaw, why = self._mag_cal.yaw(sample.mag)
                if yaw is None:
                    self._counts["rejected_nonfinite" if why == "nonfinite" else "mag_rejected"] += 1
                    return
                self._ingest(float(sample.stamp), "mag", np.array([yaw]), self._mag_R, YAW_ONLY)

    def on_scan(self, scan: LaserScan) -> None:
        with self._lock:
            if self._matcher is None:
                self._counts["scans_skipped"] += 1
                return
            if scan.stamp == self._last_scan_stamp:
                self._counts["duplicates"] += 1  # the same revolution handed over twice
                return
            self._last_scan_stamp = scan.stamp
            offs = np.asarray(scan.time_offsets, dtype=float)
            if not math.isfinite(scan.stamp) or not np.all(np.isfinite(offs)):
                self._counts["rejected_nonfinite"] += 1
                return
            mask = scan.valid_mask()
            if len(offs):
                ref = 0.5 * (float(offs.min()) + float(offs.max()))
            else:
                ref = 0.0
            pts = scan.points_base(mask)
            dts = offs[mask] - ref

            def make() -> tuple[np.ndarray, np.ndarray] | None:
                return self._match(pts, dts)

            self._ingest(float(scan.stamp) + ref, "scan", None, None, POSE, make=make)

    def on_pose(self, pose: Pose2D, cov: np.ndarray, stamp: float) -> None:
        """An absolute pose measurement of base_link in the map (e.g. an operator's fix)."""
        with self._lock:
            z = np.array([pose.x, pose.y, pose.yaw], dtype=float)
            R = np.asarray(cov, dtype=float)
            if (R.shape != (3, 3) or not np.all(np.isfinite(z)) or not np.all(np.isfinite(R))
                    or not math.isfinite(stamp)):
                self._counts["rejected_nonfinite"] += 1
                return
            R = 0.5 * (R + R.T)
            w = np.linalg.eigvalsh(R)
            if not (w[0] >= 1e-12 and w[-1] <= 1e4):  # not a covariance, or no information at all
                self._counts["rejected_implausible"] += 1
                return
            self._ingest(float(stamp), "pose", z, R, POSE)

    def estimate(self, t: float | None = None) -> Estimate:
        """The state at ``t`` (default: the newest measurement), predicted forward if needed."""
        with self._lock:
            t_req = self._ekf_t if t is None or not math.isfinite(t) else float(t)
            x, P, ts = self._state_at(t_req)
            healthy, reason = self._health(x, P, t_req)
            return Estimate(Pose2D(x[0], x[1], x[YAW]), Twist2D(x[VX], x[VY], x[WZ]), P, ts, healthy,
                            reason, float(x[BG]))

    def stats(self) -> dict:
        with self._lock:
            out = dict(self._counts)
            out["scan_match_reasons"] = dict(self._reasons)
            out["gated_by_kind"] = dict(self._gated_by_kind)
            out["covariance_repairs"] = self._ekf.repairs
            out["window_records"] = len(self._hist)
            return out

    # internals --------------------------------------------------------------------------------
    def _reset_locked(self, pose: Pose2D, t: float, bias: float) -> None:
        p = self.params
        x = np.zeros(N_STATE)
        x[0], x[1], x[YAW], x[BG] = pose.x, pose.y, pose.yaw, bias
        P = np.zeros((N_STATE, N_STATE))
        P[0, 0] = P[1, 1] = p.initial_std_m ** 2
        P[YAW, YAW] = p.initial_std_rad ** 2
        P[VX, VX] = P[VY, VY] = 0.05 ** 2
        P[WZ, WZ] = 0.1 ** 2
        P[BG, BG] = p.initial_gyro_bias_std_radps ** 2 if p.estimate_gyro_bias else 1e-12
        self._ekf.x, self._ekf.P = x, P
        self._ekf_t = t
        self._t_floor = t            # nothing before a reset is fused
        self._t_max = t
        self._base = (t, x.copy(), P.copy())
        self._hist: list[_Record] = []
        self._future: list[float] = []
        self._consec: dict[str, int] = {}
        self._last_odom_t = t
        self._last_scan_ok_t = t
        self._last_scan_reason = ""

    def _restore(self, t: float, x: np.ndarray, P: np.ndarray) -> None:
        self._ekf.x, self._ekf.P, self._ekf_t = x.copy(), P.copy(), t

    def _ingest(self, t: float, kind: str, z, R, model: LinearModel, make=None,
                rel_std: float | None = None) -> bool | None:
        """Fuse one measurement at its stamp (re-filtering if it is late).

        Returns True if fused, False if gated, None if rejected or dropped before the gate."""
        p = self.params
        if not math.isfinite(t):
            self._counts["rejected_nonfinite"] += 1
            return None
        if z is not None and not np.isfinite(z).all():  # R is built here, or checked by on_pose
            self._counts["rejected_nonfinite"] += 1
            return None
        if t < max(self._t_floor, self._t_max - p.history_s):
            self._counts["dropped_old"] += 1
            return None
        if t > self._t_max + p.max_time_jump_s:
            self._future = [f for f in self._future if abs(f - t) <= p.max_time_jump_s] + [t]
            if len(self._future) < 3:
                self._counts["rejected_bad_stamp"] += 1
                return None
            self._counts["time_jumps_accepted"] += 1  # three agree: the clock really moved on
            self._base = (self._ekf_t, self._ekf.x.copy(), self._ekf.P.copy())
            self._hist.clear()
        self._future.clear()

        i = len(self._hist)
        late = bool(self._hist) and t < self._hist[-1].t
        if late:
            self._counts["out_of_order"] += 1
            i = bisect.bisect_right(self._hist, t, key=lambda r: r.t)
            snap = self._hist[i - 1] if i > 0 else None
            if snap is None:
                self._restore(*self._base)
            else:
                self._restore(snap.t, snap.x, snap.P)
        elif t < self._ekf_t:
            # only an un-recorded step (a rejected scan) moved the filter past t: restart from
            # the newest snapshot
            snap = self._hist[-1] if self._hist else None
            self._restore(*((snap.t, snap.x, snap.P) if snap else self._base))

        self._step_to(t)
        if make is not None:
            made = make()
            rec = None if made is None else _Record(t, kind, made[0], made[1], model)
        else:
            rec = _Record(t, kind, z, R, model)
            rec.rel_std = rel_std
        fused = None
        if rec is not None:
            fused = self._fuse(rec, first=True)
            self._hist.insert(i, rec)
            self._t_max = max(self._t_max, t)
        if late:
            for r in self._hist[i + 1:] if rec is not None else self._hist[i:]:
                self._step_to(r.t)
                self._fuse(r, first=False)
                self._counts["replayed"] += 1
        self._prune()
        return fused

    def _prune(self) -> None:
        horizon = self._t_max - self.params.history_s
        n = 0
        while n < len(self._hist) - 1 and self._hist[n].t < horizon:
            n += 1
        if n:
            last = self._hist[n - 1]
            self._base = (last.t, last.x, last.P)
            del self._hist[:n]

    def _step_to(self, t: float) -> None:
        dt = t - self._ekf_t
        if dt > 0.0:
            x0, P0 = self._ekf.x, self._ekf.P
            try:
                self._ekf.predict_dt(dt)
            except (np.linalg.LinAlgError, ValueError, FloatingPointError):
                self._ekf.x, self._ekf.P = x0, P0
                self._counts["numerical_failures"] += 1
            self._ekf_t = t

    def _fuse(self, rec: _Record, first: bool) -> bool:
        """Gate and fuse ``rec`` at the filter's current time; store the state after it."""
        p = self.params
        ekf = self._ekf
        x0, P0 = ekf.x.copy(), ekf.P.copy()
        kind = rec.kind
        R = rec.R
        if rec.rel_std is not None:
            std = R + rec.rel_std * np.abs(ekf.x[VX:WZ + 1])
            R = np.diag(std * std)
        if first:
            n_gated = self._consec.get(kind, 0)
            if kind == "scan":
                if p.scan_match.relocalize_after and n_gated >= p.scan_match.relocalize_after:
                    y, _, _ = ekf.innovation(rec.z, rec.model, R)
                    rec.inflate, rec.force = y * y, True
            elif kind in ("odom", "gyro") and p.gate_force_after and n_gated >= p.gate_force_after:
                rec.force = True
        if rec.inflate is not None:
            ekf.P = ekf.P.copy()
            ekf.P[:3, :3] += np.diag(rec.inflate)
        threshold = None if (rec.force or not p.gating) else self._gate[rec.model.dim]
        try:
            fused, _ = ekf.gated_update(rec.z, rec.model, R, threshold)
            bad = not np.isfinite(ekf.x).all()  # a non-finite P raises in repair_covariance
        except (np.linalg.LinAlgError, ValueError, FloatingPointError):
            fused, bad = False, True
        if bad:
            ekf.x, ekf.P = x0, P0
            fused = False
            if first:
                self._counts["numerical_failures"] += 1
        rec.x, rec.P = ekf.x.copy(), ekf.P.copy()
        if first and not bad:
            if fused:
                self._consec[kind] = 0
                self._counts["forced_after_gating"] += rec.force and kind != "scan"
                self._counts["scan_relocalized"] += rec.force and kind == "scan"
                if kind == "scan":
                    self._counts["scan_match_accepted"] += 1
                    self._last_scan_ok_t = max(self._last_scan_ok_t, rec.t)
                else:
                    self._counts[f"{kind}_fused"] += 1
            else:
                self._consec[kind] = self._consec.get(kind, 0) + 1
                self._counts["gated_measurements"] += 1
                self._gated_by_kind[kind] = self._gated_by_kind.get(kind, 0) + 1
                if kind == "scan":
                    self._last_scan_reason = "gated"
        return fused

    def _match(self, pts: np.ndarray, dts: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Scan match against the prior at the filter's current time; None if rejected."""
        sp = self.params.scan_match
        x, P = self._ekf.x, self._ekf.P
        if sp.deskew and len(pts):
            pts = deskew(pts, dts, x[VX], x[VY], x[WZ])
        std_m = math.sqrt(max(np.linalg.eigvalsh(P[:2, :2])[-1], 0.0))
        std_rad = math.sqrt(max(P[YAW, YAW], 0.0))
        res = self._matcher.match(pts, Pose2D(x[0], x[1], x[YAW]), std_m, std_rad)
        self.last_match = res
        self._counts["scan_match_searches"] += res.searched
        if not res.ok:
            self._counts["scan_match_rejected"] += 1
            self._reasons[res.reason] = self._reasons.get(res.reason, 0) + 1
            self._last_scan_reason = res.reason
            return None
        return np.array([res.pose.x, res.pose.y, res.pose.yaw]), res.cov

    def _state_at(self, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        if t >= self._ekf_t:
            x, P, t0 = self._ekf.x, self._ekf.P, self._ekf_t
        else:
            i = bisect.bisect_right(self._hist, t, key=lambda r: r.t)
            if i > 0:
                r = self._hist[i - 1]
                x, P, t0 = r.x, r.P, r.t
            else:
                t0, x, P = self._base
                if t < t0:
                    return x.copy(), P.copy(), t0
        dt = t - t0
        if dt <= 0.0:
            return x.copy(), P.copy(), t0
        xn, F, c, s = propagate(x, dt)
        Pn = F @ P @ F.T + process_noise(self._noise, dt, c, s)
        return xn, 0.5 * (Pn + Pn.T), t

    def _health(self, x: np.ndarray, P: np.ndarray, t: float) -> tuple[bool, str]:
        p = self.params
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(P))):
            return False, "state is not finite"
        quiet = t - self._last_odom_t
        if quiet > p.odom_timeout_s:
            return False, f"no wheel odometry for {quiet:.2f} s (limit {p.odom_timeout_s:g} s)"
        std_m = math.sqrt(max(np.linalg.eigvalsh(P[:2, :2])[-1], 0.0))
        if std_m > p.max_position_std_m:
            return False, f"position uncertainty {std_m:.3f} m > {p.max_position_std_m:g} m"
        std_rad = math.sqrt(max(P[YAW, YAW], 0.0))
        if std_rad > p.max_yaw_std_rad:
            return False, f"yaw uncertainty {std_rad:.3f} rad > {p.max_yaw_std_rad:g} rad"
        if self._matcher is not None:
            since = t - self._last_scan_ok_t
            if since > p.scan_match_timeout_s:
                why = f" (last: {self._last_scan_reason})" if self._last_scan_reason else ""
                return False, f"no scan match accepted for {since:.1f} s{why}"
        return True, ""


def deskew(pts: np.ndarray, dts: np.ndarray, vx: float, vy: float, wz: float) -> np.ndarray:
    """Move base-frame points measured ``dts`` (s) after the reference time into the reference
    base frame, assuming the body twist (vx, vy, wz) is constant over the revolution."""
    dts = np.asarray(dts, dtype=float)
    th = wz * dts
    c, s = np.cos(th), np.sin(th)
    if abs(wz) < 1e-9:
        dx, dy = vx * dts, vy * dts
    else:
        dx = (vx * s - vy * (1.0 - c)) / wz
        dy = (vx * (1.0 - c) + vy * s) / wz
    out = np.empty_like(pts)
    out[:, 0] = dx + c * pts[:, 0] - s * pts[:, 1]
    out[:, 1] = dy + s * pts[:, 0] + c * pts[:, 1]
    return out
