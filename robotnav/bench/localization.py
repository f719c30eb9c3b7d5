"""``robotnav bench localization``: EKF step and scan-match cost, and accuracy on a patrol.

Speed, each against a baseline measured in the same run:
- one EKF predict + update (7 states, 3-D odometry measurement): our filter core (mecanum
  model, gate, covariance repair) against filterpy's stock ``predict()`` + ``update()`` with a
  constant F;
- the localisation stage of a 20 Hz control cycle as the stack drives it (the newest wheel
  report, ~5 IMU samples, a 720-beam scan every other cycle, then ``estimate``), per cycle over a
  patrol: gyro samples fused in groups (the default) against each sample fused on its own;
- one scan match of a 720-beam scan on the lab map from a tracking prior (3 cm, 2 cm, 1 deg
  off): our vectorised Gauss-Newton against ``scipy.optimize.least_squares`` (Cauchy loss, same
  residuals and analytic Jacobian); and the coarse search used on an uncertain prior.

Accuracy: a synthetic patrol of the lab (encoder quantisation 1320 counts/rev, 2 % wheel slip,
gyro noise 0.005 rad/s + bias 0.01 rad/s, 1 % lidar range noise, 2 % dropouts, unmapped boxes
and two walking people), 600 s (60 s with --quick), with and without scan matching; the same
for 120 s without the gyro-bias state (what it buys); and the recovery from a 0.3 m / 10 deg
initial error.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from scipy.optimize import least_squares

from robotnav.bench import median_ms
from robotnav.control.kinematics import MecanumKinematics
from robotnav.core import resources
from robotnav.core.types import Pose2D
from robotnav.localization.ekf import ODOM, MecanumEKF, ProcessNoise
from robotnav.localization.localizer import Localizer
from robotnav.localization.params import LocalizationParams
from robotnav.localization.scanmatch import ScanMatcher
from robotnav.maps.io import load_map
from robotnav.sim.scene import Scene, box, pacer
from robotnav.sim.streams import SensorSpec, SyntheticRun, run_localizer
from robotnav.sim.trajectories import EllipsePatrol, Still

KIN = MecanumKinematics(0.0485, 0.095, 0.105)
CPR = 1320
LAB_YAML = resources.bundled("map") / "lab.yaml"
CLUTTER = [box(7.7, 1.2, 0.4, 0.4), box(0.3, 4.3, 0.4, 0.6), box(3.1, 5.7, 0.4, 0.4)]  # unmapped
PEOPLE = [pacer((3.0, 1.5), (3.0, 4.5), 0.5), pacer((6.0, 5.2), (7.5, 1.5), 0.4)]


def lab_map():
    return load_map(LAB_YAML)


def patrol_scene(grid) -> Scene:
    """The lab with unmapped boxes and two people walking back and forth."""
    return Scene(grid, CLUTTER, PEOPLE)


def _bench_ekf(repeat: int) -> dict:
    p = LocalizationParams()
    noise = ProcessNoise(p.accel_std_mps2, p.alpha_std_radps2, p.gyro_bias_walk_radps, p.pose_walk_m,
                         p.yaw_walk_rad)
    R = np.diag([p.odom_std_vx_mps, p.odom_std_vy_mps, p.odom_std_wz_radps]) ** 2
    z = np.array([0.3, 0.1, 0.2])
    ours = MecanumEKF(noise)
    ours.x = np.array([1.0, 2.0, 0.3, 0.3, 0.1, 0.2, 0.0])
    ours.P = np.eye(7) * 0.01

    def ours_step():
        ours.predict_dt(0.02)
        ours.gated_update(z, ODOM, R, 16.27)

    stock = ExtendedKalmanFilter(7, 3)
    stock.x = ours.x.copy()
    stock.P = np.eye(7) * 0.01
    stock.F = np.eye(7)
    stock.Q = np.eye(7) * 1e-5
    H = ODOM.H

    def stock_step():
        stock.predict()
        stock.update(z, lambda x: H, lambda x: H @ x, R=R)

    ekf_ms = median_ms(ours_step, repeat, warmup=50)
    stock_ms = median_ms(stock_step, repeat, warmup=50)

    return {"ekf_predict_update_ms": ekf_ms, "filterpy_stock_predict_update_ms": stock_ms,
            "ekf_vs_stock_ratio": ekf_ms / stock_ms}


def _stack_cycles(grid, duration_s: float, seed: int = 11) -> list[tuple[float, list]]:
    """A patrol's messages as the control loop hands them over at 20 Hz: per cycle the newest
    wheel report, every IMU sample and the newest scan that arrived during the cycle."""
    run = SyntheticRun(patrol_scene(grid), EllipsePatrol(), KIN, SensorSpec(),
                       duration_s=duration_s, seed=seed)
    cycles: list[tuple[float, list]] = []
    cur: dict[str, Any] = {"wheel": None, "imu": [], "scan": None}
    t_next = 0.05
    for arrival, kind, msg in run.events():
        while arrival > t_next:
            msgs = ([("wheel", cur["wheel"])] if cur["wheel"] is not None else []) + \
                   [("imu", m) for m in cur["imu"]] + \
                   ([("scan", cur["scan"])] if cur["scan"] is not None else [])
            cycles.append((t_next, msgs))
            cur, t_next = {"wheel": None, "imu": [], "scan": None}, t_next + 0.05
        if kind == "imu":
            cur["imu"].append(msg)
        else:
            cur[kind] = msg
    return cycles


def _bench_cycle(grid, duration_s: float, repeat: int) -> dict:
    """The localisation stage of one control cycle (wheel report, ~5 IMU samples, a scan every
    other cycle, then ``estimate``), per cycle over a patrol; the baseline is the same filter
    with every gyro sample fused on its own (``gyro_batch_s: 0``)."""
    cycles = _stack_cycles(grid, duration_s)
    out = {}
    for label, batch in (("cycle", LocalizationParams().gyro_batch_s), ("cycle_per_sample_gyro", 0.0)):
        per = []
        for _ in range(repeat):
            loc = Localizer(LocalizationParams(gyro_batch_s=batch), KIN, grid, EllipsePatrol().start,
                            0.0, CPR)
            h: dict[str, Callable[[Any], object]] = {"wheel": loc.on_wheel_state, "imu": loc.on_imu,
                                                     "scan": loc.on_scan}
            ms = []
            for t, msgs in cycles:
                t0 = time.perf_counter()
                for kind, m in msgs:
                    h[kind](m)
                loc.estimate(t)
                ms.append((time.perf_counter() - t0) * 1e3)
            per.append(ms)
        med = np.median(np.array(per), axis=0)[20:]  # per cycle, median over the repeats
        scan = np.array([any(k == "scan" for k, _ in msgs) for _, msgs in cycles])[20:]
        out[f"localization_{label}_p50_ms"] = float(np.percentile(med, 50))
        out[f"localization_{label}_p99_ms"] = float(np.percentile(med, 99))
        out[f"localization_{label}_scan_p50_ms"] = float(np.median(med[scan]))
        out[f"localization_{label}_noscan_p50_ms"] = float(np.median(med[~scan]))
    out["localization_cycle_speedup_p50"] = (out["localization_cycle_per_sample_gyro_p50_ms"]
                                             / out["localization_cycle_p50_ms"])
    return out


def _scan_at(grid, pose: Pose2D, seed: int = 3):
    spec = SensorSpec(scan_rate_hz=10.0)
    run = SyntheticRun(Scene(grid), Still(pose), KIN, spec, duration_s=0.2, seed=seed)
    scan = run.scan(0.0)
    return scan.points_base()


def _bench_scan_match(grid, repeat: int) -> dict:
    p = LocalizationParams().scan_match
    matcher = ScanMatcher(grid, p)
    truth = Pose2D(2.0, 2.0, 0.4)
    pts = _scan_at(grid, truth)
    prior = Pose2D(truth.x + 0.03, truth.y - 0.02, truth.yaw + math.radians(1.0))
    res = matcher.match(pts, prior, 0.02, 0.01)
    gn_ms = median_ms(lambda: matcher.match(pts, prior, 0.02, 0.01), repeat, warmup=3)

    field = matcher.field
    local0 = field.origin_inv.compose(prior)
    px, py = pts[:, 0], pts[:, 1]

    def fun(v):
        x, y, th = v
        c, s = math.cos(th), math.sin(th)
        r, _, _, inside = field.lookup(x + c * px - s * py, y + s * px + c * py)
        return np.where(inside, np.clip(r, -p.outlier_m, p.outlier_m), p.outlier_m)

    def jac(v):
        x, y, th = v
        c, s = math.cos(th), math.sin(th)
        qx, qy = x + c * px - s * py, y + s * px + c * py
        _, gx, gy, inside = field.lookup(qx, qy)
        J = np.stack([gx, gy, gy * (qx - x) - gx * (qy - y)], axis=-1)
        J[~inside] = 0.0
        return J

    def baseline():
        return least_squares(fun, local0.as_array(), jac=jac, loss="cauchy", f_scale=p.robust_scale_m,
                             xtol=1e-6, ftol=1e-8)

    sol = baseline()
    base_ms = median_ms(baseline, max(5, repeat // 4), warmup=1)
    base_pose = field.origin.compose(Pose2D(*sol.x))
    far = Pose2D(truth.x + 0.25, truth.y - 0.15, truth.yaw + math.radians(10))
    search_res = matcher.match(pts, far, 0.3, 0.2)  # uncertain enough to run the coarse search
    assert search_res.searched
    search_ms = median_ms(lambda: matcher.match(pts, far, 0.3, 0.2), max(5, repeat // 10), warmup=1)
    return {"scan_points": int(len(pts)), "scan_match_ms": gn_ms, "scan_match_baseline_ms": base_ms,
            "scan_match_speedup": base_ms / gn_ms,
            "scan_match_error_m": truth.distance_to(res.pose),
            "scan_match_yaw_error_rad": abs(res.pose.yaw - truth.yaw),
            "scan_match_iterations": res.iterations,
            "baseline_error_m": truth.distance_to(base_pose),
            "scan_match_with_search_ms": search_ms,
            "search_recovered_error_m": truth.distance_to(search_res.pose)}


class _Timed:
    """Wraps a Localizer to total the CPU time its handlers take."""

    def __init__(self, loc):
        self.loc, self.seconds = loc, 0.0

    def __getattr__(self, name):
        fn = getattr(self.loc, name)
        if not (name.startswith("on_") or name == "estimate"):  # (the queue is fused at estimate)
            return fn

        def timed(*args):
            t0 = time.perf_counter()
            out = fn(*args)
            self.seconds += time.perf_counter() - t0
            return out
        return timed


def patrol(grid, duration_s: float, scan_matching: bool, seed: int = 11,
           initial_error: Pose2D | None = None, gyro_bias_state: bool = True) -> dict:
    traj = EllipsePatrol()
    run = SyntheticRun(patrol_scene(grid), traj, KIN, SensorSpec(), duration_s=duration_s, seed=seed)
    start = traj.start if initial_error is None else traj.start.compose(initial_error)
    params = LocalizationParams(scan_matching=scan_matching, estimate_gyro_bias=gyro_bias_state)
    loc = Localizer(params, KIN, grid, start, 0.0, CPR)
    timed = _Timed(loc)
    out = run_localizer(run, timed)
    f = dict(out["figures"])
    f["localizer_cpu_s_per_sim_s"] = timed.seconds / duration_s
    errs = np.array([e.pose.distance_to(t) for e, t in zip(out["estimates"], out["truths"], strict=True)])
    ok = np.flatnonzero(errs < 0.02)
    f["first_cycle_within_2cm_s"] = float((ok[0] + 1) / 20.0) if ok.size else None
    st = out["stats"]
    f.update({k: st[k] for k in ("scan_match_accepted", "dropped_old", "rejected_nonfinite",
                                 "out_of_order", "numerical_failures")})
    f["scan_match_reasons"] = st["scan_match_reasons"]
    return f


def run(quick: bool = False) -> dict:
    grid = lab_map()
    repeat = 300 if quick else 3000
    out: dict[str, Any] = {"map": grid.name or str(LAB_YAML)}
    out.update(_bench_ekf(repeat))
    out.update(_bench_cycle(grid, 15.0 if quick else 60.0, 3 if quick else 5))
    out.update(_bench_scan_match(grid, 30 if quick else 200))
    print(f"map {out['map']}")
    print(f"  EKF predict+update     median {out['ekf_predict_update_ms'] * 1e3:7.1f} us   "
          f"filterpy stock {out['filterpy_stock_predict_update_ms'] * 1e3:7.1f} us   "
          f"ratio {out['ekf_vs_stock_ratio']:.2f}")
    for label, name in (("cycle", "gyro in groups"), ("cycle_per_sample_gyro", "gyro per sample")):
        print(f"  control cycle, {name:15s} p50 {out[f'localization_{label}_p50_ms']:6.3f} ms  p99 "
              f"{out[f'localization_{label}_p99_ms']:6.3f} ms  (with a scan {out[f'localization_{label}_scan_p50_ms']:6.3f}"
              f", without {out[f'localization_{label}_noscan_p50_ms']:6.3f})")
    print(f"  control cycle speed-up of the gyro groups: {out['localization_cycle_speedup_p50']:.2f}x (p50)")
    print(f"  scan match {out['scan_points']} pts median {out['scan_match_ms']:7.3f} ms   "
          f"least_squares {out['scan_match_baseline_ms']:7.3f} ms   speedup "
          f"{out['scan_match_speedup']:.1f}x   error {out['scan_match_error_m'] * 1e3:.1f} mm "
          f"(baseline {out['baseline_error_m'] * 1e3:.1f} mm), {out['scan_match_iterations']} iterations")
    print(f"  with coarse search     median {out['scan_match_with_search_ms']:7.3f} ms   "
          f"(prior 0.29 m / 10 deg off, std 0.3 m / 0.2 rad -> "
          f"{out['search_recovered_error_m'] * 1e3:.1f} mm)")
    dur = 60.0 if quick else 600.0
    for label, sm in (("scan_matching", True), ("odometry_imu_only", False)):
        t0 = time.perf_counter()
        f = patrol(grid, dur, sm)
        f["wall_s"] = time.perf_counter() - t0
        out[f"patrol_{label}"] = f
        print(f"  patrol {dur:.0f} s {label:18s} rmse {f['loc_rmse_m'] * 100:6.2f} cm  yaw rmse "
              f"{f['loc_yaw_rmse_rad']:.4f} rad  final {f['loc_final_error_m'] * 100:6.2f} cm  max "
              f"{f['loc_max_error_m'] * 100:6.2f} cm  rejected {f['scan_match_rejected']}  gated "
              f"{f['gated_measurements']}  unhealthy {f['unhealthy_cycles']}/{f['cycles']}  "
              f"cpu {f['localizer_cpu_s_per_sim_s'] * 100:.1f}%")
    dur_b = 30.0 if quick else 120.0
    for sm in (True, False):  # what the gyro-bias state buys
        fb = patrol(grid, dur_b, sm, gyro_bias_state=False)
        label = "scan_matching" if sm else "odometry_imu_only"
        out[f"patrol_{label}_without_gyro_bias_state"] = fb
        print(f"  patrol {dur_b:.0f} s {label:18s} WITHOUT the gyro-bias state: rmse "
              f"{fb['loc_rmse_m'] * 100:6.2f} cm  yaw rmse {fb['loc_yaw_rmse_rad']:.4f} rad  final "
              f"{fb['loc_final_error_m'] * 100:6.2f} cm")
    f = patrol(grid, 10.0, True, initial_error=Pose2D(0.3 * math.cos(0.6), 0.3 * math.sin(0.6),
                                                      math.radians(10)))
    out["recovery_0p3m_10deg"] = f
    print(f"  recovery from 0.3 m / 10 deg: within 2 cm after {f['first_cycle_within_2cm_s']} s, "
          f"final {f['loc_final_error_m'] * 100:.2f} cm")
    return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in out.items()}

