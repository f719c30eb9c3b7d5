"""The localiser the control loop calls: sensors in, a trusted (or flagged) pose estimate out.

It composes the pieces of this package: :class:`~robotnav.localization.odometry.WheelOdometry`
(encoder counts to a twist), the EKF (:mod:`~robotnav.localization.ekf`), the scan matcher, one
typed record per measurement kind (:mod:`~robotnav.localization.measurements`), the re-filter
window (:class:`~robotnav.localization.history.MeasurementHistory`), gyro batching
(:class:`~robotnav.localization.gyro_batching.GyroBatcher`) and the health checks
(:class:`~robotnav.localization.health.HealthMonitor`). What stays here is checking the input,
queueing, admitting in stamp order, and fusing (gating and counting) with replay.

Time. Each ``on_*`` call checks its input at once (duplicates, non-finite or implausible values
are counted and skipped) and queues the measurement; the queue is fused, in stamp order, when the
estimate (or the stats) is asked for, or when it holds ``_MAX_PENDING`` measurements. Fusing one
control cycle's measurements sorted by stamp costs no re-filtering for the usual within-cycle
disorder (odometry stamped at its interval's midpoint, a scan at its mid-revolution time).

The filter predicts to each measurement's own stamp. Every fused measurement is kept for
``history_s`` together with the filter state right after it. A measurement older than one already
fused but inside that window is handled by re-filtering: the state is restored to the snapshot just
before its stamp, it is fused there, and the later measurements are fused again in stamp order
(the same measurement values, nothing recounted). This is exact; predicting backwards is not (the
process noise does not run in reverse). Older than the window: dropped and counted. Scans are
matched once, against the prior at the scan's mid-revolution time, and the match is what is
replayed. Gyro samples are fused in groups (see :mod:`~robotnav.localization.gyro_batching`); a
late sample or odometry measurement regroups the run it falls in, so the result depends on the
stamps only, not on the arrival order or on when the estimate is asked for.

Bad input never reaches the state: non-finite or implausible values, non-finite or far-future
stamps are counted and skipped; a measurement the Mahalanobis gate rejects is counted; if an
update still produces a non-finite state or a singular innovation the previous state is restored
and counted.

Not thread-safe by design of the callers (one control loop), but guarded by a lock anyway so a
driver thread may call ``on_*`` directly.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
from scipy.special import chdtri

from robotnav.core.types import BeamTrig, ImuSample, LaserScan, Pose2D, Twist2D, WheelState
from robotnav.localization import _ekf_kernels, _kernels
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
    MecanumEKF,
    ProcessNoise,
)
from robotnav.localization.gyro_batching import GyroBatcher, Item, item_order
from robotnav.localization.health import HealthMonitor, position_std, yaw_std
from robotnav.localization.history import MeasurementHistory
from robotnav.localization.magnetometer import MagCalibration
from robotnav.localization.measurements import (
    GyroMeasurement,
    GyroSample,
    MagMeasurement,
    Measurement,
    PoseMeasurement,
    ScanMatchMeasurement,
    WheelMeasurement,
    YawRateMeasurement,
)
from robotnav.localization.odometry import OdomReject, WheelOdometry
from robotnav.localization.params import LocalizationParams
from robotnav.localization.scanmatch import MatchResult, ScanMatcher, deskew
from robotnav.maps.grid import OccupancyGrid

__all__ = ["Estimate", "Localizer", "deskew"]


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
        return position_std(self.cov)

    @property
    def yaw_std_rad(self) -> float:
        return yaw_std(self.cov)


def _stamp(r: Measurement) -> float:
    return r.t


_MAX_PENDING = 48   # fuse the queue at this length even if nobody asks (bounded memory and delay)

_COUNTERS = (
    "odom_fused", "gyro_fused", "mag_fused", "pose_fused", "scan_match_accepted",
    "scan_match_rejected", "scan_match_searches", "scan_relocalized", "scans_skipped",
    "gated_measurements", "forced_after_gating", "dropped_old", "rejected_nonfinite",
    "rejected_implausible", "rejected_bad_stamp", "time_jumps_accepted", "out_of_order",
    "replayed", "numerical_failures", "odom_gaps", "odom_out_of_order", "mag_uncalibrated",
    "mag_rejected", "duplicates",
)

_ODOM_REJECTS = {"nonfinite": "rejected_nonfinite", "implausible": "rejected_implausible",
                 "gap": "odom_gaps", "out_of_order": "odom_out_of_order", "duplicate": "duplicates"}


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
        self._trig = BeamTrig()  # the beams' cos and sin, kept from one scan to the next
        self._mag_cal = MagCalibration.from_params(p.magnetometer)
        self._gate = {d: float(chdtri(d, 1.0 - p.gate_probability)) for d in (1, 2, 3)}  # chi-square quantiles
        self._batcher = GyroBatcher(p.gyro_batch_s, p.gyro_z_std_radps ** 2)
        self._mag_R = np.array([[p.magnetometer.yaw_std_rad ** 2]])
        self._odom_base = np.array([p.odom_std_vx_mps, p.odom_std_vy_mps, p.odom_std_wz_radps])
        self._counts = dict.fromkeys(_COUNTERS, 0)
        self._reasons: dict[str, int] = {}
        self._gated_by_kind: dict[str, int] = {}
        self._last_match: MatchResult | None = None
        self._last_imu_stamp = self._last_scan_stamp = math.nan
        self._seq = 0
        self._pending: list[Measurement] = []
        t0 = float(t0)
        self._health = HealthMonitor(p, self._matcher is not None, t0)
        self._hist = MeasurementHistory(t0, self._ekf.x, self._ekf.P)
        self._reset_locked(initial_pose, t0, bias=0.0)

    # public API -------------------------------------------------------------------------------
    def reset(self, pose: Pose2D, t: float) -> None:
        """Restart at ``pose`` (initial uncertainty, zero twist) at time ``t``; keeps the gyro bias."""
        with self._lock:
            self._flush()
            b = float(self._ekf.x[BG])
            self._reset_locked(pose, float(t), bias=b if math.isfinite(b) else 0.0)

    def set_mag_calibration(self, cal: MagCalibration | None) -> None:
        """Install (or remove) a magnetometer calibration; the magnetometer is used only with one."""
        with self._lock:
            self._mag_cal = cal

    @property
    def last_match(self) -> MatchResult | None:
        """The newest scan match (accepted or not)."""
        with self._lock:
            self._flush()
            return self._last_match

    def on_wheel_state(self, ws: WheelState) -> None:
        with self._lock:
            out = self._odom.update(ws)
            if isinstance(out, OdomReject):
                if out.reason == "first":
                    self._health.wheels_heard(float(ws.stamp))
                else:
                    self._counts[_ODOM_REJECTS[out.reason]] += 1
                    if out.reason == "gap":
                        self._health.wheels_heard(float(ws.stamp))
                return
            z = out.twist
            rel: float | None
            if self.params.standstill_s and out.still_s >= self.params.standstill_s:
                std = np.maximum(0.5 * self._odom.standstill_bound(out.still_s), 1e-4)
                R, rel = np.diag(std * std), None
            else:
                # slip noise grows with speed: scaled at fusion time by the filter's speed, not the
                # measured one (a measurement-dependent weight biases towards small readings)
                R, rel = self._odom_base, self.params.odom_rel_std
            seq = self._admit(out.stamp, z)
            if seq is not None:
                self._push(WheelMeasurement(out.stamp, seq, z, R, ODOM, rel_std=rel, wheel_t=float(ws.stamp)))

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
                t = float(sample.stamp)
                seq = self._admit(t, None)
                if seq is not None:
                    self._pending.append(GyroMeasurement(t, seq, None, None, GYRO,
                                                         samples=[GyroSample(t, seq, g)]))
            if p.use_magnetometer and sample.mag is not None:
                if self._mag_cal is None:
                    self._counts["mag_uncalibrated"] += 1
                else:
                    yaw, why = self._mag_cal.yaw(sample.mag)
                    if yaw is None:
                        self._counts["rejected_nonfinite" if why == "nonfinite" else "mag_rejected"] += 1
                    else:
                        t, z = float(sample.stamp), np.array([yaw])
                        seq = self._admit(t, z)
                        if seq is not None:
                            self._pending.append(MagMeasurement(t, seq, z, self._mag_R, YAW_ONLY))
            self._flush_if_full()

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
            idx = np.flatnonzero(mask)
            ca, sa = self._trig(scan.angles)
            m = scan.mount  # scan.points_base(mask) compiled
            pts = _kernels.base_points(scan.ranges[idx], ca, sa, idx, float(m.x), float(m.y), math.cos(m.yaw),
                                       math.sin(m.yaw))
            dts = offs[idx] - ref

            def match() -> tuple[np.ndarray, np.ndarray] | None:
                return self._match(pts, dts)

            t = float(scan.stamp) + ref
            seq = self._admit(t, None)
            if seq is not None:
                self._push(ScanMatchMeasurement(t, seq, None, None, POSE, match=match))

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
            seq = self._admit(float(stamp), z)
            if seq is not None:
                self._push(PoseMeasurement(float(stamp), seq, z, R, POSE))

    def estimate(self, t: float | None = None) -> Estimate:
        """The state at ``t`` (default: the newest measurement), predicted forward if needed."""
        with self._lock:
            self._flush()
            t_req = self._ekf_t if t is None or not math.isfinite(t) else float(t)
            x, P, ts = self._state_at(t_req)
            healthy, reason = self._health.check(x, P, t_req)
            return Estimate(Pose2D(x[0], x[1], x[YAW]), Twist2D(x[VX], x[VY], x[WZ]), P, ts, healthy,
                            reason, float(x[BG]))

    def stats(self) -> dict:
        with self._lock:
            self._flush()
            out: dict = dict(self._counts)
            out["scan_match_reasons"] = dict(self._reasons)
            out["gated_by_kind"] = {k: n for k, n in self._gated_by_kind.items() if n}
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
        self._t_arrived = t          # newest stamp queued (for the out_of_order count)
        self._hist.rebase(t, x, P)
        self._future: list[float] = []
        self._consec: dict[str, int] = {}
        self._health.reset(t)

    def _restore(self, t: float, x: np.ndarray, P: np.ndarray) -> None:
        self._ekf.x, self._ekf.P, self._ekf_t = x, P, t

    def _admit(self, t: float, z: np.ndarray | None) -> int | None:
        """Check a stamp (and values) for the queue: the measurement's sequence number, or None if
        rejected. (R is built by the handlers, or checked by on_pose.)"""
        if not math.isfinite(t):
            self._counts["rejected_nonfinite"] += 1
            return None
        if z is not None and not np.isfinite(z).all():
            self._counts["rejected_nonfinite"] += 1
            return None
        if t < self._t_arrived:
            self._counts["out_of_order"] += 1
        elif t <= self._t_max + self.params.max_time_jump_s:  # (a far-future stamp is no reference)
            self._t_arrived = t
        self._seq += 1
        return self._seq

    def _push(self, rec: Measurement) -> None:
        self._pending.append(rec)
        self._flush_if_full()

    def _flush_if_full(self) -> None:
        if len(self._pending) >= _MAX_PENDING:
            self._flush()

    def _flush(self) -> None:
        """Admit the queued measurements in stamp order and fuse them."""
        if not self._pending:
            return
        p = self.params
        pending = sorted(self._pending, key=_stamp)  # stable: equal stamps keep their arrival order
        self._pending = []
        batch: list[Measurement] = []
        for rec in pending:
            t = rec.t
            if t < max(self._t_floor, self._t_max - p.history_s):
                self._counts["dropped_old"] += 1
                continue
            if t > self._t_max + p.max_time_jump_s:
                self._future = [f for f in self._future if abs(f - t) <= p.max_time_jump_s] + [t]
                if len(self._future) < 3:
                    self._counts["rejected_bad_stamp"] += 1
                    continue
                self._counts["time_jumps_accepted"] += 1  # three agree: the clock really moved on
                self._merge(batch)
                batch = []
                self._hist.rebase(self._ekf_t, self._ekf.x, self._ekf.P)
                self._t_arrived = t
            self._future.clear()
            batch.append(rec)
            self._t_max = max(self._t_max, t)
        self._merge(batch)
        self._hist.prune(self._t_max - p.history_s)

    def _merge(self, batch: list[Measurement]) -> None:
        """Fuse admitted measurements (sorted by stamp), re-filtering from the earliest one they
        precede; the gyro measurements from there on are regrouped with the new samples."""
        if not batch:
            return
        hist = self._hist
        i = hist.insertion_point(batch[0].t)
        k = hist.last_yaw_rate_before(i)  # the newest gyro or odometry measurement before the new ones
        if k >= 0:
            g = hist.records[k]
            if isinstance(g, GyroMeasurement) and self._batcher.affects(g, batch):
                i = k
        lead = hist.lead_after(k, i)
        if i < len(hist) or batch[0].t < self._ekf_t:
            # late (or only an un-recorded step, a rejected scan, moved the filter past it):
            # restart from the snapshot just before
            self._restore(*hist.snapshot_before(i))
        items: list[Item] = []
        for rec in hist.take_from(i):
            if isinstance(rec, GyroMeasurement):
                self._undo_counts(rec)
                items.extend(rec.samples)
            else:
                items.append(rec)
        for rec in batch:
            if isinstance(rec, GyroMeasurement):
                items.extend(rec.samples)
            else:
                items.append(rec)
        items.sort(key=item_order)
        for rec in self._batcher.regroup(items, lead):
            if not isinstance(rec, ScanMatchMeasurement):  # the prediction and the update in one call
                again = rec.fused
                self._step_fuse(rec, first=not again)
                if again:
                    self._counts["replayed"] += 1
                elif isinstance(rec, WheelMeasurement):
                    self._health.wheels_heard(rec.wheel_t)
                hist.append(rec)
                continue
            self._step_to(rec.t)
            if rec.fused:
                self._fuse(rec, first=False)
                self._counts["replayed"] += 1
            else:
                if isinstance(rec, ScanMatchMeasurement) and rec.match is not None:
                    made = rec.match()
                    rec.match = None
                    if made is None:
                        continue
                    rec.z, rec.R = made
                self._fuse(rec, first=True)
                if isinstance(rec, WheelMeasurement):
                    self._health.wheels_heard(rec.wheel_t)
            hist.append(rec)

    def _undo_counts(self, rec: Measurement) -> None:
        """Take back what a measurement's first fusion counted (it is about to be fused anew)."""
        for key, n in rec.counted:
            if key == "gated":
                self._gated_by_kind[rec.kind] -= 1
                self._consec[rec.kind] = max(self._consec.get(rec.kind, 0) - 1, 0)
            else:
                self._counts[key] -= n
        rec.counted = []
        rec.x = rec.P = None
        rec.force, rec.inflate = False, None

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

    def _count(self, rec: Measurement, key: str, n: int = 1) -> None:
        self._counts[key] += n
        rec.counted.append((key, n))

    def _fuse(self, rec: Measurement, first: bool) -> bool:
        """Gate and fuse ``rec`` at the filter's current time; store the state after it."""
        p = self.params
        ekf = self._ekf
        x0, P0 = ekf.x, ekf.P   # never changed in place: references suffice
        kind = rec.kind
        z, R = _values(rec)
        if isinstance(rec, WheelMeasurement) and rec.rel_std is not None:
            std = R + rec.rel_std * np.abs(x0[VX:WZ + 1])
            R = np.diag(std * std)
        if first:
            n_gated = self._consec.get(kind, 0)
            if isinstance(rec, ScanMatchMeasurement):
                if p.scan_match.relocalize_after and n_gated >= p.scan_match.relocalize_after:
                    y, _, _ = ekf.innovation(z, rec.model, R)
                    rec.inflate, rec.force = y * y, True
            else:
                self._force_if_gated_too_often(rec)
        if rec.inflate is not None:
            ekf.P = P0.copy()
            ekf.P[:3, :3] += np.diag(rec.inflate)
        threshold = self._threshold(rec)
        try:
            fused, _ = ekf.gated_update(z, rec.model, R, threshold)
            # a fused state is finite (the update raises otherwise, and so does repair_covariance
            # for a non-finite P); a gated one is the state before, checked here
            bad = not fused and not np.isfinite(ekf.x).all()
        except (np.linalg.LinAlgError, ValueError, FloatingPointError):
            fused, bad = False, True
        if bad:
            ekf.x, ekf.P = x0, P0
            fused = False
            if first:
                self._count(rec, "numerical_failures")
        return self._settle(rec, first, fused, bad)

    def _step_fuse(self, rec: Measurement, first: bool) -> bool:
        """``_step_to(rec.t)`` and ``_fuse(rec, first)`` of an odometry, gyro, yaw or pose
        measurement (one compiled call: :meth:`MecanumEKF.predict_and_update`; the scan's match
        needs the predicted state first, and its relocalisation the innovation)."""
        ekf = self._ekf
        z, R = _values(rec)
        if first:
            self._force_if_gated_too_often(rec)
        threshold = self._threshold(rec)
        rel = rec.rel_std if isinstance(rec, WheelMeasurement) else None
        dt = rec.t - self._ekf_t
        x_in = ekf.x
        try:
            predicted, fused, failed = ekf.predict_and_update(dt, z, rec.model, R, rel, threshold)
        except (np.linalg.LinAlgError, ValueError, FloatingPointError):
            if ekf.x is not x_in:
                raise  # (the filter took the predicted state: not the kernel's own error)
            self._step_to(rec.t)  # raised inside the kernel: the two calls handle it as they did
            return self._fuse(rec, first)
        if dt > 0.0:
            if predicted < 0:  # as _step_to: the prediction was dropped, the filter's time moves on
                self._counts["numerical_failures"] += 1
            self._ekf_t = rec.t
        # the filter holds the state the update started from unless it fused; a gated one is
        # checked here, as _fuse does
        bad = failed or (not fused and not np.isfinite(ekf.x).all())
        if bad:
            fused = False
            if first:
                self._count(rec, "numerical_failures")
        return self._settle(rec, first, fused, bad)

    def _force_if_gated_too_often(self, rec: Measurement) -> None:
        """A yaw rate gated ``gate_force_after`` times in a row is fused past the gate."""
        p = self.params
        if isinstance(rec, YawRateMeasurement) and p.gate_force_after and self._consec.get(rec.kind, 0) >= p.gate_force_after:
            rec.force = True

    def _threshold(self, rec: Measurement) -> float | None:
        """The gate's d^2 threshold for ``rec`` (None: not gated)."""
        return None if (rec.force or not self.params.gating) else self._gate[rec.model.dim]

    def _settle(self, rec: Measurement, first: bool, fused: bool, bad: bool) -> bool:
        """After ``rec``'s update: store the state on it and count what its first fusion did."""
        ekf = self._ekf
        kind = rec.kind
        rec.x, rec.P = ekf.x, ekf.P
        if first and not bad:
            if fused:
                self._consec[kind] = 0
                if rec.force:
                    self._count(rec, "forced_after_gating" if kind != "scan" else "scan_relocalized")
                if isinstance(rec, ScanMatchMeasurement):
                    self._count(rec, "scan_match_accepted")
                    self._health.scan_accepted(rec.t)
                elif isinstance(rec, GyroMeasurement):
                    self._count(rec, "gyro_fused", len(rec.samples))
                else:
                    self._count(rec, f"{kind}_fused")
            else:
                self._consec[kind] = self._consec.get(kind, 0) + 1
                self._count(rec, "gated_measurements")
                self._gated_by_kind[kind] = self._gated_by_kind.get(kind, 0) + 1
                rec.counted.append(("gated", 1))
                if isinstance(rec, ScanMatchMeasurement):
                    self._health.scan_not_used("gated")
        return fused

    def _match(self, pts: np.ndarray, dts: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Scan match against the prior at the filter's current time; None if rejected."""
        sp = self.params.scan_match
        x, P = self._ekf.x, self._ekf.P
        if self._matcher is None:
            return None
        if sp.deskew and len(pts):
            # compiled, the arithmetic of scanmatch.deskew
            pts = _kernels.deskew(np.ascontiguousarray(pts, dtype=float), np.ascontiguousarray(dts, dtype=float),
                                  float(x[VX]), float(x[VY]), float(x[WZ]))
        res = self._matcher.match(pts, Pose2D(x[0], x[1], x[YAW]), position_std(P), yaw_std(P))
        self._last_match = res
        self._counts["scan_match_searches"] += res.searched
        if not res.ok:
            self._counts["scan_match_rejected"] += 1
            self._reasons[res.reason] = self._reasons.get(res.reason, 0) + 1
            self._health.scan_not_used(res.reason)
            return None
        return np.array([res.pose.x, res.pose.y, res.pose.yaw]), res.cov

    def _state_at(self, t: float) -> tuple[np.ndarray, np.ndarray, float]:
        if t >= self._ekf_t:
            x, P, t0 = self._ekf.x, self._ekf.P, self._ekf_t
        else:
            t0, x, P = self._hist.state_before(t)
            if t < t0:
                return x.copy(), P.copy(), t0
        dt = t - t0
        if dt <= 0.0:
            return x.copy(), P.copy(), t0
        nz = self._noise  # the EKF's predict (compiled), without touching the filter
        xn, Pn, _ = _ekf_kernels.predict(x, P, dt, nz.accel_std_mps2, nz.alpha_std_radps2,
                                         nz.gyro_bias_walk_radps, nz.pose_walk_m, nz.yaw_walk_rad)
        return xn, Pn, t


def _values(rec: Measurement) -> tuple[np.ndarray, np.ndarray]:
    """``rec``'s measurement and noise (a record without them is a bug upstream)."""
    if rec.z is None or rec.R is None:
        raise RuntimeError(f"a {rec.kind} measurement reached the filter without its values")
    return rec.z, rec.R
