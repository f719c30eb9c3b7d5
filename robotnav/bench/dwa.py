"""``robotnav bench dwa``: one DWA control cycle, vectorised, against a per-candidate baseline.

The cycle: a mecanum window of 15 x 11 x 13 = 2145 candidates, 20 steps of 75 ms, a 720-beam
scan of a 4 m x 3 m room with a box 0.6 m ahead (so the scan raster has points to rasterise),
the room's static clearance field, 5 moving obstacles within 2.5 m. The
baseline, in the same run, scores the same candidates one at a time in Python: a rollout loop
per candidate, then numpy over that candidate's 20 points for the field, the 720 scan points and
the 5 obstacles. It also times the two ways of getting scan clearance at every rollout point:
the rasterised window with one EDT (what the controller uses) against a cKDTree query.
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np
from scipy.spatial import cKDTree

from robotnav.bench import median_ms, normalised, reference_ms
from robotnav.config import LimitsConfig
from robotnav.control.clearance import build_window
from robotnav.control.dwa import DWAController
from robotnav.control.kinematics import MecanumKinematics, integrate_twist
from robotnav.control.params import DWAParams
from robotnav.control.rollout import rollout_xy
from robotnav.core.types import Pose2D, Twist2D, wrap_angle
from robotnav.maps.grid import OccupancyGrid

LIMITS = LimitsConfig(max_vx_mps=0.5, max_vy_mps=0.4, max_wz_radps=1.5, max_ax_mps2=1.0,
                      max_ay_mps2=1.0, max_alpha_radps2=3.0, max_wheel_speed_radps=30.0, min_vx_mps=-0.2)
FOOTPRINT_M = 0.18
PERIOD_S = 0.05


def scene(seed: int = 7):
    """Room map, robot state, 720-point scan (map frame) and 5 moving obstacles."""
    rng = np.random.default_rng(seed)
    res = 0.05
    occ = np.zeros((80, 100), bool)  # 5 m x 4 m map with a 4 m x 3 m room inside
    occ[10, 10:91] = occ[70, 10:91] = True
    occ[10:71, 10] = occ[10:71, 90] = True
    box = (2.7, 2.4, 3.0, 2.8)  # ahead-left of the robot, in the map and in the scan
    occ[48:56, 54:60] = True
    grid = OccupancyGrid(occ, res)
    pose = Pose2D(2.0, 2.0, 0.3)
    # scan: the room's walls (analytic rectangle 0.5..4.5 x 0.5..3.5) and the box, 1 cm noise
    a = np.linspace(-math.pi, math.pi, 720, endpoint=False) + pose.yaw
    c, s = np.cos(a), np.sin(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(c > 0, (4.5 - pose.x) / c, (0.5 - pose.x) / c)
        ty = np.where(s > 0, (3.5 - pose.y) / s, (0.5 - pose.y) / s)
        t1x, t2x = (box[0] - pose.x) / c, (box[2] - pose.x) / c
        t1y, t2y = (box[1] - pose.y) / s, (box[3] - pose.y) / s
        near = np.maximum(np.minimum(t1x, t2x), np.minimum(t1y, t2y))
        far = np.minimum(np.maximum(t1x, t2x), np.maximum(t1y, t2y))
    r = np.minimum(np.abs(tx), np.abs(ty))
    hit_box = (near <= far) & (near > 0)
    r = np.where(hit_box, np.minimum(r, near), r) + rng.normal(0, 0.01, a.size)
    scan = np.stack([pose.x + r * c, pose.y + r * s], axis=-1)
    ang = rng.uniform(-math.pi, math.pi, 5)
    dist = rng.uniform(1.0, 2.5, 5)
    obstacles = np.stack([pose.x + dist * np.cos(ang), pose.y + dist * np.sin(ang),
                          rng.uniform(-0.8, 0.8, 5), rng.uniform(-0.8, 0.8, 5), np.full(5, 0.2)], axis=-1)
    return grid, pose, Twist2D(0.3, 0.1, 0.2), (4.0, 2.6), scan, obstacles


def baseline_cycle(ctrl: DWAController, pose, velocity, goal, field, scan, obstacles):
    """A straightforward DWA: the same window and rules, one candidate at a time in Python."""
    p, r_fp, lim = ctrl.params, ctrl.footprint_radius_m, ctrl.limits
    times = ctrl.times
    cands = ctrl.candidates(velocity)
    s_ref = float(np.hypot(cands[:, 0], cands[:, 1]).max())
    half_cell = 0.5 * field.resolution
    n_stob = max(2, -(-len(times) // 4))

    def clearance(pts):
        c = np.minimum(field.distance_at(pts) - half_cell,
                       np.hypot(pts[:, None, 0] - scan[None, :, 0], pts[:, None, 1] - scan[None, :, 1]).min(axis=1))
        return np.maximum(c, 0.0)

    raw = []
    for vx, vy, wz in cands:
        x, y, th = pose.x, pose.y, pose.yaw
        xs, ys = [], []
        for _ in times:
            c, s = math.cos(th), math.sin(th)
            x += (vx * c - vy * s) * p.sim_dt_s
            y += (vx * s + vy * c) * p.sim_dt_s
            th += wz * p.sim_dt_s
            xs.append(x)
            ys.append(y)
        pts = np.column_stack([xs, ys])
        clear = clearance(pts)
        # stob's path: the same turn, the translation at the fastest candidate's speed
        speed = math.hypot(vx, vy)
        k = s_ref / speed if speed > 1e-9 else 1.0
        q, path = pose, []
        for _ in range(n_stob):
            q = integrate_twist(q, Twist2D(vx * k, vy * k, wz), times[-1] / n_stob)
            path.append((q.x, q.y))
        stob_clear = min(float(clear.min()), float(clearance(np.array(path)).min()))
        ox = obstacles[:, 0][None, :] + obstacles[:, 2][None, :] * times[:, None]
        oy = obstacles[:, 1][None, :] + obstacles[:, 3][None, :] * times[:, None]
        gap = float((np.hypot(pts[:, 0:1] - ox, pts[:, 1:2] - oy) - obstacles[:, 4][None, :]).min()) - r_fp
        hit = clear <= r_fp
        t_stop = max(abs(vx) / lim.max_ax_mps2, abs(vy) / lim.max_ay_mps2, abs(wz) / lim.max_alpha_radps2)
        free = speed * (times[int(np.argmax(hit))] - p.sim_dt_s) if hit.any() else \
            speed * times[-1] + min(max(clear[-1] - r_fp, 0.0), p.stob_cap_m)
        ok = not hit.any() and gap > 0 and speed * (ctrl.control_period_s + t_stop / 2) <= free
        chord = math.atan2(y - pose.y, x - pose.x)
        bearing = math.atan2(goal[1] - pose.y, goal[0] - pose.x)
        dev = abs(wrap_angle(bearing - chord)) if math.hypot(x - pose.x, y - pose.y) > 1e-6 else math.pi / 2
        dev = (1 - p.yaw_weight) * dev + p.yaw_weight * abs(wrap_angle(th - pose.yaw))
        progress = math.hypot(goal[0] - pose.x, goal[1] - pose.y) - math.hypot(goal[0] - x, goal[1] - y)
        raw.append((ok, math.pi - dev, min(max(stob_clear - r_fp, 0.0), p.stob_cap_m),
                    min(max(gap, 0.0), p.dyob_cap_m), max(progress, 0.0) / times[-1]))
    ok = np.array([r[0] for r in raw])
    terms = np.array([r[1:] for r in raw]) * ok[:, None]
    sums = terms.sum(axis=0)
    w = np.array([p.alpha_head, p.beta_stob, p.delta_dyob, p.gamma_velo]) * p.sigma
    total = np.where(ok, (terms / np.where(sums > 0, sums, 1.0)) @ w, -np.inf)
    return cands[int(np.argmax(total))] if ok.any() else np.zeros(3)


def run(quick: bool = False) -> dict:
    params = DWAParams(samples_vx=15, samples_vy=11, samples_wz=13)
    ctrl = DWAController(params, LIMITS, MecanumKinematics(0.0485, 0.095, 0.105), FOOTPRINT_M, PERIOD_S)
    grid, pose, vel, goal, scan, obstacles = scene()
    field = grid.distance
    kw = dict(static_field=field, scan_points_xy=scan, dynamic_obstacles=obstacles)
    res = ctrl.compute(pose, vel, goal, **kw)
    k, t = res.candidates.shape[0], len(res.times)
    repeat = 30 if quick else 300
    cycle = median_ms(lambda: ctrl.compute(pose, vel, goal, **kw), repeat=repeat, warmup=5)
    # the fastest of short batches: what the cycle costs when the other processes leave a core free
    cycle_best = min(median_ms(lambda: ctrl.compute(pose, vel, goal, **kw), repeat=5, warmup=0)
                     for _ in range(repeat // 5))
    base_choice = baseline_cycle(ctrl, pose, vel, goal, field, scan, obstacles)
    base = median_ms(lambda: baseline_cycle(ctrl, pose, vel, goal, field, scan, obstacles),
                     repeat=1 if quick else 5, warmup=0)

    # scan clearance at all K*T rollout points: rasterised window + EDT vs a KD-tree of the scan
    px, py = rollout_xy(pose.x, pose.y, pose.yaw, res.candidates, ctrl.times.astype(np.float32), np.float32)
    m = params.stob_cap_m + FOOTPRINT_M + 0.1
    bounds = (pose.x + px.min() - m, pose.y + py.min() - m, pose.x + px.max() + m, pose.y + py.max() + m)

    def raster():
        w = build_window(bounds, None, scan, params.local_resolution_m)
        assert w is not None  # a scan is given
        return w.relative_to(pose.x, pose.y).at(px, py)

    def kdtree():
        q = np.stack([px.ravel() + pose.x, py.ravel() + pose.y], axis=-1)
        return cKDTree(scan).query(q, k=1, distance_upper_bound=2.0)[0]

    raster_ms = median_ms(raster, repeat=repeat // 3, warmup=2)
    kd_ms = median_ms(kdtree, repeat=max(3, repeat // 30), warmup=1)
    out = {
        "candidates": int(k), "steps": int(t), "scan_points": int(len(scan)),
        "dynamic_obstacles": int(len(obstacles)),
        "cycle_ms_median": round(cycle, 3), "baseline_ms_median": round(base, 1),
        "speedup": round(base / cycle, 1),
        "cycle_ms_best_batch": round(cycle_best, 3),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "scan_clearance_raster_ms": round(raster_ms, 3), "scan_clearance_kdtree_ms": round(kd_ms, 3),
        "chosen_twist": [round(float(x), 4) for x in res.twist.as_array()],
        "baseline_twist": [round(float(x), 4) for x in base_choice],
        "default_candidates": int(len(DWAController(DWAParams(), LIMITS, ctrl.kinematics, FOOTPRINT_M,
                                                    PERIOD_S).candidates(vel))),
    }
    default_ctrl = DWAController(dataclasses.replace(DWAParams()), LIMITS, ctrl.kinematics, FOOTPRINT_M, PERIOD_S)
    default_ms = round(median_ms(lambda: default_ctrl.compute(pose, vel, goal, **kw), repeat=repeat, warmup=5), 3)
    out["default_cycle_ms_median"] = default_ms
    ref = reference_ms(3)
    out["reference_ms"] = round(ref, 2)
    out["cycle_ms_median_normalised"] = round(normalised(cycle, ref), 3)
    out["default_cycle_ms_median_normalised"] = round(normalised(default_ms, ref), 3)
    print(f"candidates {k} x steps {t}, scan {len(scan)} points, {len(obstacles)} moving obstacles")
    print(f"  vectorised cycle   median {cycle:8.3f} ms   (best 5-run batch median {cycle_best:.3f} ms,"
          f" load average {out['load_average_1min']})")
    print(f"  per-candidate base median {base:8.1f} ms   speedup {base / cycle:6.1f}x")
    print(f"  scan clearance at {k * t} points: raster+EDT {raster_ms:.3f} ms, cKDTree {kd_ms:.3f} ms")
    print(f"  default params ({out['default_candidates']} candidates): median {out['default_cycle_ms_median']:.3f} ms")
    print(f"  chosen twist {out['chosen_twist']}  baseline's {out['baseline_twist']}")
    print(f"  reference (heapq A*) {ref:.1f} ms: normalised cycle {out['cycle_ms_median_normalised']:.3f} ms, "
          f"default params {out['default_cycle_ms_median_normalised']:.3f} ms")
    return out
