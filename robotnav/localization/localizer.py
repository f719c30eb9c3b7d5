"""The localiser the control loop calls: sensors in, a trusted (or flagged) pose estimate out.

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
replayed.

Gyro samples are fused in groups: the samples between two odometry measurements form a run;
the run's first sample is fused on its own (so odometry's coarse yaw rate never stands for longer
than one gyro interval), the rest in groups spanning at most ``gyro_batch_s``, each as its mean
rate at its mean stamp with the variance divided by the number of samples. Under the filter's
constant-rate, white-acceleration model this is nearly the information of the separate samples
(the yaw between two group means is integrated by the trapezoid rule, through the yaw/rate
correlation), at about half the filter updates per control cycle. A late sample, or a late
odometry measurement, regroups the run it falls in (re-filtering from there), so the result
depends on the stamps only, not on the arrival order or on when the estimate is asked for.

Bad input never reaches the state: non-finite or implausible values, non-finite or far-future
stamps are counted and skipped; a measurement the Mahalanobis gate rejects is counted; if an
update still produces a non-finite state or a singular innovation the previous state is restored
and counted. ``estimate().healthy`` is False with a reason when the wheels have been silent for
``odom_timeout_s``, the uncertainty exceeds its limits, or (with scan matching on) no scan has
matched for ``scan_match_timeout_s``.

The filter never changes its ``x`` or ``P`` in place (every step makes new arrays), so snapshots
share those arrays instead of copying them.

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

from robotnav.core.types import ImuSample, LaserScan, Pose2D, Twist2D, WheelState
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
        return _position_std(self.cov)

    @property
    def yaw_std_rad(self) -> float:
        return float(math.sqrt(max(self.cov[YAW, YAW], 0.0)))


class _Record:
    """One measurement: queued, then fused (or gated) in the re-filter window with the state after it."""

    __slots__ = ("t", "seq", "kind", "z", "R", "model", "rel_std", "force", "inflate", "x", "P",
                 "make", "samples", "lead", "wheel_t", "counted")

    def __init__(self, t: float, seq: int, kind: str, z, R, model: LinearModel) -> None:
        self.t, self.seq, self.kind, self.z, self.R, self.model = t, seq, kind, z, R, model
        self.rel_std: float | None = None  # R is then stds (base) + rel_std * |state twist|
        self.force = False
        self.inflate: np.ndarray | None = None
        self.x = self.P = None             # the state after the first fusion (None: not fused yet)
        self.make = None                   # scan: runs the match against the prior at fusion time
        self.samples: list[tuple[float, int, float]] | None = None  # gyro: (stamp, seq, rate), averaged
        self.lead = False                  # gyro: the first sample after another measurement
        self.wheel_t = 0.0                 # odometry: the wheel report's own stamp
        self.counted: list[tuple[str, int]] = []  # counters its first fusion raised (undone if amended)


def _stamp(r: _Record) -> float:
    return r.t


def _order(r: _Record) -> tuple[float, int]:
    return r.t, r.seq


_SPLITS = ("gyro", "odom")  # measurements of the yaw rate: they shape the gyro groups
_MAX_PENDING = 48   # fuse the queue at this length even if nobody asks (bounded memory and delay)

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
        self._gyro_var = p.gyro_z_std_radps ** 2
        self._mag_R = np.array([[p.magnetometer.yaw_std_rad ** 2]])
        self._odom_base = np.array([p.odom_std_vx_mps, p.odom_std_vy_mps, p.odom_std_wz_radps])
        self._counts = dict.fromkeys(_COUNTERS, 0)
        self._reasons: dict[str, int] = {}
        self._gated_by_kind: dict[str, int] = {}
        self._last_match: MatchResult | None = None
        self._last_imu_stamp = self._last_scan_stamp = math.nan
        self._seq = 0
        self._pending: list[_Record] = []
        self._reset_locked(initial_pose, float(t0), bias=0.0)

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
            rec = self._queue(out.stamp, "odom", z, R, ODOM)
            if rec is not None:
                rec.rel_std = rel
                rec.wheel_t = float(ws.stamp)
                self._flush_if_full()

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
                rec = self._queue(float(sample.stamp), "gyro", None, None, GYRO)
                if rec is not None:
                    rec.samples = [(rec.t, rec.seq, g)]
            if p.use_magnetometer and sample.mag is not None:
                if self._mag_cal is None:
                    self._counts["mag_uncalibrated"] += 1
                else:
                    yaw, why = self._mag_cal.yaw(sample.mag)
                    if yaw is None:
                        self._counts["rejected_nonfinite" if why == "nonfinite" else "mag_rejected"] += 1
                    else:
                        self._queue(float(sample.stamp), "mag", np.array([yaw]), self._mag_R, YAW_ONLY)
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
            pts = scan.points_base(mask)
            dts = offs[mask] - ref

            def make() -> tuple[np.ndarray, np.ndarray] | None:
                return self._match(pts, dts)

            rec = self._queue(float(scan.stamp) + ref, "scan", None, None, POSE)
            if rec is not None:
                rec.make = make
                self._flush_if_full()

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
            if self._queue(float(stamp), "pose", z, R, POSE) is not None:
                self._flush_if_full()

    def estimate(self, t: float | None = None) -> Estimate:
        """The state at ``t`` (default: the newest measurement), predicted forward if needed."""
        with self._lock:
            self._flush()
            t_req = self._ekf_t if t is None or not math.isfinite(t) else float(t)
            x, P, ts = self._state_at(t_req)
            healthy, reason = self._health(x, P, t_req)
            return Estimate(Pose2D(x[0], x[1], x[YAW]), Twist2D(x[VX], x[VY], x[WZ]), P, ts, healthy,
                            reason, float(x[BG]))

    def stats(self) -> dict:
        with self._lock:
            self._flush()
            out = dict(self._counts)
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
        self._base = (t, x, P)
        self._base_lead = True       # whether the first gyro sample after the base stands alone
        self._hist: list[_Record] = []
        self._future: list[float] = []
        self._consec: dict[str, int] = {}
        self._last_odom_t = t
        self._last_scan_ok_t = t
        self._last_scan_reason = ""

    def _restore(self, t: float, x: np.ndarray, P: np.ndarray) -> None:
        self._ekf.x, self._ekf.P, self._ekf_t = x, P, t

    def _queue(self, t: float, kind: str, z, R, model: LinearModel) -> _Record | None:
        """Check a stamp and queue a measurement for the next fusion; None if rejected."""
        if not math.isfinite(t):
            self._counts["rejected_nonfinite"] += 1
            return None
        if z is not None and not np.isfinite(z).all():  # R is built here, or checked by on_pose
            self._counts["rejected_nonfinite"] += 1
            return None
        if t < self._t_arrived:
            self._counts["out_of_order"] += 1
        elif t <= self._t_max + self.params.max_time_jump_s:  # (a far-future stamp is no reference)
            self._t_arrived = t
        self._seq += 1
        rec = _Record(t, self._seq, kind, z, R, model)
        self._pending.append(rec)
        return rec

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
        batch: list[_Record] = []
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
                self._base = (self._ekf_t, self._ekf.x, self._ekf.P)
                self._base_lead = True
                self._hist.clear()
                self._t_arrived = t
            self._future.clear()
            batch.append(rec)
            self._t_max = max(self._t_max, t)
        self._merge(batch)
        self._prune()

    def _gyro_group(self, samples: list[tuple[float, int, float]], lead: bool) -> _Record:
        """One gyro measurement from samples (stamp, seq, rate): mean rate at the mean stamp."""
        n = len(samples)
        t = math.fsum(smp[0] for smp in samples) / n
        z = np.array([math.fsum(smp[2] for smp in samples) / n])
        rec = _Record(t, samples[0][1], "gyro", z, np.array([[self._gyro_var / n]]), GYRO)
        rec.samples = samples
        rec.lead = lead
        return rec

    def _affects(self, g: _Record, new: list[_Record]) -> bool:
        """Whether the newest gyro measurement before the new ones changes with them."""
        if new[0].t < g.samples[-1][0]:
            return True  # something lands inside its span: a sample joins, or odometry splits it
        first = next((r for r in new if r.kind in _SPLITS), None)
        return (first is not None and first.kind == "gyro" and not g.lead
                and first.t - g.samples[0][0] <= self.params.gyro_batch_s)

    def _regroup(self, items: list, lead: bool) -> list[_Record]:
        """Group gyro samples into measurements. ``items`` holds records and raw samples (stamp,
        seq, rate), sorted by (stamp, seq); ``lead``: whether the first sample follows odometry.

        Samples between two odometry measurements form a run. The run's first sample is a
        measurement on its own, so odometry's (coarse) yaw rate never stands for longer than one
        gyro interval; the rest are cut into groups spanning at most ``gyro_batch_s``, each fused
        as its mean rate at its mean stamp. Other measurements (scans, poses) do not cut a run."""
        width = self.params.gyro_batch_s
        out: list[_Record] = []
        run: list[tuple[float, int, float]] = []
        for it in items:
            if isinstance(it, tuple):
                if lead or width <= 0.0:
                    out.append(self._gyro_group([it], lead))
                    lead = False
                    continue
                if run and it[0] - run[0][0] > width:
                    out.append(self._gyro_group(run, False))
                    run = []
                run.append(it)
            else:
                if it.kind in _SPLITS:
                    if run:
                        out.append(self._gyro_group(run, False))
                        run = []
                    lead = True
                out.append(it)
        if run:
            out.append(self._gyro_group(run, False))
        out.sort(key=_order)
        return out

    def _merge(self, batch: list[_Record]) -> None:
        """Fuse admitted measurements (sorted by stamp), re-filtering from the earliest one they
        precede; the gyro measurements from there on are regrouped with the new samples."""
        if not batch:
            return
        hist = self._hist
        i = bisect.bisect_right(hist, batch[0].t, key=_stamp)
        k = i - 1  # the newest gyro or odometry measurement before the new ones
        while k >= 0 and hist[k].kind not in _SPLITS:
            k -= 1
        if k >= 0 and hist[k].kind == "gyro" and self._affects(hist[k], batch):
            i = k
        lead = (hist[k].kind == "odom" or (hist[k].kind == "gyro" and i == k and hist[k].lead)
                if k >= 0 else self._base_lead)
        if i < len(hist) or batch[0].t < self._ekf_t:
            # late (or only an un-recorded step, a rejected scan, moved the filter past it):
            # restart from the snapshot just before
            if i > 0:
                snap = hist[i - 1]
                self._restore(snap.t, snap.x, snap.P)
            else:
                self._restore(*self._base)
        items: list = []
        for rec in hist[i:]:
            if rec.kind == "gyro":
                self._undo_counts(rec)
                items.extend(rec.samples)
            else:
                items.append(rec)
        del hist[i:]
        for rec in batch:
            if rec.kind == "gyro":
                items.extend(rec.samples)
            else:
                items.append(rec)
        items.sort(key=lambda it: (it[0], it[1]) if isinstance(it, tuple) else (it.t, it.seq))
        for rec in self._regroup(items, lead):
            self._step_to(rec.t)
            if rec.x is not None:
                self._fuse(rec, first=False)
                self._counts["replayed"] += 1
            else:
                if rec.make is not None:
                    made = rec.make()
                    rec.make = None
                    if made is None:
                        continue
                    rec.z, rec.R = made
                self._fuse(rec, first=True)
                if rec.kind == "odom":
                    self._last_odom_t = max(self._last_odom_t, rec.wheel_t)
            hist.append(rec)

    def _undo_counts(self, rec: _Record) -> None:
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

    def _prune(self) -> None:
        horizon = self._t_max - self.params.history_s
        hist = self._hist
        n = 0
        while n < len(hist) - 1 and hist[n].t < horizon:
            n += 1
        if n:
            last = hist[n - 1]
            self._base = (last.t, last.x, last.P)
            kinds = [r.kind for r in hist[:n] if r.kind in _SPLITS]
            if kinds:
                self._base_lead = kinds[-1] == "odom"
            del hist[:n]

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

    def _count(self, rec: _Record, key: str, n: int = 1) -> None:
        self._counts[key] += n
        rec.counted.append((key, n))

    def _fuse(self, rec: _Record, first: bool) -> bool:
        """Gate and fuse ``rec`` at the filter's current time; store the state after it."""
        p = self.params
        ekf = self._ekf
        x0, P0 = ekf.x, ekf.P   # never changed in place: references suffice
        kind = rec.kind
        R = rec.R
        if rec.rel_std is not None:
            std = R + rec.rel_std * np.abs(x0[VX:WZ + 1])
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
            ekf.P = P0.copy()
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
                self._count(rec, "numerical_failures")
        rec.x, rec.P = ekf.x, ekf.P
        if first and not bad:
            if fused:
                self._consec[kind] = 0
                if rec.force:
                    self._count(rec, "forced_after_gating" if kind != "scan" else "scan_relocalized")
                if kind == "scan":
                    self._count(rec, "scan_match_accepted")
                    self._last_scan_ok_t = max(self._last_scan_ok_t, rec.t)
                elif kind == "gyro":
                    self._count(rec, "gyro_fused", len(rec.samples))
                else:
                    self._count(rec, f"{kind}_fused")
            else:
                self._consec[kind] = self._consec.get(kind, 0) + 1
                self._count(rec, "gated_measurements")
                self._gated_by_kind[kind] = self._gated_by_kind.get(kind, 0) + 1
                rec.counted.append(("gated", 1))
                if kind == "scan":
                    self._last_scan_reason = "gated"
        return fused

    def _match(self, pts: np.ndarray, dts: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Scan match against the prior at the filter's current time; None if rejected."""
        sp = self.params.scan_match
        x, P = self._ekf.x, self._ekf.P
        if sp.deskew and len(pts):
            pts = deskew(pts, dts, x[VX], x[VY], x[WZ])
        std_m = _position_std(P)
        std_rad = math.sqrt(max(P[YAW, YAW], 0.0))
        res = self._matcher.match(pts, Pose2D(x[0], x[1], x[YAW]), std_m, std_rad)
        self._last_match = res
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
        std_m = _position_std(P)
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


def _position_std(P: np.ndarray) -> float:
    """Square root of the larger eigenvalue of the position block (closed form for 2x2)."""
    a, b, c = float(P[0, 0]), float(P[0, 1]), float(P[1, 1])
    lam = 0.5 * (a + c) + math.hypot(0.5 * (a - c), b)
    return math.sqrt(lam) if lam > 0.0 else 0.0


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
