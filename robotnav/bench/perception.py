"""``robotnav bench perception``: one full perception step on a 720-beam scan.

Scene: a 10 m x 8 m room, two boxes the map does not know (one 0.18 m from a wall), two moving
circles (0.3 and 1.2 m/s), the robot driving and turning, 1 % range noise; scans are cast beforehand (not timed). Timed: the full
``Perception.update`` (points, de-skew, layer update, explanation, clustering, tracking), its
stages (clustering also without the test that keeps objects close to a wall apart from it, for
its cost), and the costmap rebuild (merge + EDT, which runs only when the layer changed; and the
windowed update of the static field the stack uses instead). Baseline,
measured in the same run: the same layer update done the simple way, a Python loop over beams
walking each beam's cells (Bresenham).
"""

from __future__ import annotations

import math
import os
import statistics
import time

import numpy as np

from robotnav.bench import median_ms
from robotnav.control.kinematics import integrate_twist
from robotnav.core.types import Pose2D, Twist2D
from robotnav.perception.clusters import find_clusters
from robotnav.perception.local_layer import LocalLayer
from robotnav.perception.params import PerceptionParams
from robotnav.perception.perception import Perception
from robotnav.perception.scan_points import scan_to_points
from robotnav.perception.tracking import Tracker
from robotnav.perception.union_field import with_union_distance
from robotnav.sim import scene as sim
from robotnav.sim.synthetic_scans import scan_from

TARGET_STEP_MS = 1.5


def _scene(n_scans: int):
    static = sim.room()
    world = sim.Scene(static, [sim.box(6.0, 5.5, 0.5, 0.5), sim.box(4.0, 0.48, 0.5, 0.4)],
                      [sim.walker(6.0, 1.0, 0.0, 0.3, 0.2), sim.walker(8.5, 4.5, -1.2, 0.0, 0.25)])
    rng = np.random.default_rng(7)
    twist = Twist2D(0.3, 0.0, 0.2)
    pose = Pose2D(2.5, 3.5, 0.1)
    frames = []
    for k in range(n_scans):
        scan = scan_from(world, 0.1 * k, pose, twist, rng=rng)
        frames.append((scan, integrate_twist(pose, twist, float(scan.time_offsets[-1]))))
        pose = integrate_twist(pose, twist, 0.1)
    return static, frames, twist


def _loadavg() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


def baseline_layer_update(layer: LocalLayer, points_map: np.ndarray, mark: np.ndarray,
                          sensor_map: np.ndarray) -> None:
    """The simple way: for each beam, walk its cells (Bresenham), clearing, then mark the end."""
    p = layer.params
    layer.recenter(layer.to_grid(np.asarray(sensor_map).reshape(1, 2))[0])
    L, n, res = layer.log_odds, layer.n, layer.resolution
    sx, sy = (np.floor(np.asarray(sensor_map) / res).astype(int) - layer.g0).tolist()
    margin = int(math.ceil(p.clear_margin_m / res))
    for (px, py), m in zip(points_map.tolist(), mark.tolist(), strict=True):
        ex, ey = int(math.floor(px / res)) - int(layer.g0[0]), int(math.floor(py / res)) - int(layer.g0[1])
        x, y = sx, sy
        dx, dy = abs(ex - x), -abs(ey - y)
        stx, sty = (1 if ex > x else -1), (1 if ey > y else -1)
        err = dx + dy
        steps = max(dx, -dy) - margin
        for _ in range(max(steps, 0)):
            if 0 <= x < n and 0 <= y < n and L[y, x] > 0.0:
                L[y, x] = max(L[y, x] - p.miss_log_odds, 0.0)
            e2 = 2 * err
            if e2 >= dy:
                err += dy
                x += stx
            if e2 <= dx:
                err += dx
                y += sty
        if m and 0 <= ex < n and 0 <= ey < n:
            L[ey, ex] = min(L[ey, ex] + p.hit_log_odds, p.max_log_odds)


def median_cpu_ms(fn, repeat: int) -> float:
    """Median CPU time of this process per call (less disturbed by other processes' load)."""
    times = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        times.append((time.process_time() - t0) * 1e3)
    return statistics.median(times)


def run(quick: bool) -> dict:
    repeat = 40 if quick else 300
    params = PerceptionParams()
    static, frames, twist = _scene(20 if quick else 40)
    perc = Perception(params, static, footprint_radius_m=0.25)
    for scan, pose in frames:  # warm up: tracks confirmed, layer populated
        perc.update(scan, pose, twist)
    i = [0]

    def step():
        scan, pose = frames[i[0] % len(frames)]
        i[0] += 1
        perc.update(scan, pose, twist)

    full_ms = median_ms(step, repeat, warmup=5)
    full_cpu_ms = median_cpu_ms(step, repeat)
    load = _loadavg()

    scan, pose = frames[-1]
    sp = scan_to_points(scan, pose, twist)
    d_map = static.distance.distance_at(sp.points_map)
    mark = d_map > params.layer_ignore_within_m + params.layer_ignore_per_m * sp.ranges
    points_ms = median_ms(lambda: scan_to_points(scan, pose, twist), repeat)
    layer = perc.layer
    layer_ms = median_ms(lambda: layer.update(sp.t_ref, sp.points_map, mark, sp.sensor_map,
                                              sp.angle_increment), repeat)
    base_layer = LocalLayer(params, static.origin)
    base_layer.log_odds[:] = layer.log_odds
    base_layer.g0 = layer.g0.copy()
    base_layer._centred = True
    base_repeat = max(5, repeat // 20)
    baseline_ms = median_ms(lambda: baseline_layer_update(base_layer, sp.points_map, mark, sp.sensor_map),
                            base_repeat)
    unexpl = d_map > params.dynamic_threshold_m
    cluster_ms = median_ms(lambda: find_clusters(sp.points_map, unexpl, sp.sensor_map,
                                                 sp.angle_increment, params.cluster_link_m,
                                                 params.min_cluster_points, sp.dt, d_map), repeat)
    # the same without the test that keeps objects standing close to a wall (no d_map)
    cluster_plain_ms = median_ms(lambda: find_clusters(sp.points_map, unexpl, sp.sensor_map,
                                                       sp.angle_increment, params.cluster_link_m,
                                                       params.min_cluster_points, sp.dt), repeat)
    clusters = find_clusters(sp.points_map, unexpl, sp.sensor_map, sp.angle_increment,
                             params.cluster_link_m, params.min_cluster_points, sp.dt).clusters
    tracker = Tracker(params)
    t = [0.0]

    def track_step():
        t[0] += 0.1
        tracker.update(t[0], clusters)

    for _ in range(10):
        track_step()
    track_ms = median_ms(track_step, repeat)
    rebuild_ms = median_ms(lambda: static.with_occupied(static.occupied | layer.overlay(static)).distance,
                           max(10, repeat // 5))
    # what the stack does instead: the static field updated near the layer only (union_field)
    union_ms = median_ms(lambda: with_union_distance(static, static.occupied | layer.overlay(static)).distance,
                         max(10, repeat // 5))

    out = {
        "beams": len(scan),
        "full_step_ms": full_ms,
        "full_step_cpu_ms": full_cpu_ms,
        "load_avg_1min": load,
        "target_step_ms": TARGET_STEP_MS,
        "meets_target": full_ms <= TARGET_STEP_MS,
        "points_ms": points_ms,
        "layer_update_ms": layer_ms,
        "baseline_layer_update_ms": baseline_ms,
        "layer_speedup": baseline_ms / layer_ms if layer_ms > 0 else None,
        "clustering_ms": cluster_ms,
        "clustering_without_wall_relief_ms": cluster_plain_ms,
        "wall_relief_cost_ratio": cluster_ms / cluster_plain_ms if cluster_plain_ms > 0 else None,
        "tracking_ms": track_ms,
        "tracks": len(tracker),
        "costmap_rebuild_ms": rebuild_ms,
        "costmap_union_rebuild_ms": union_ms,
        "costmap_cells": int(static.occupied.size),
        "repeat": repeat,
    }
    print(f"full perception step, {out['beams']} beams: {full_ms:.3f} ms median "
          f"(target <= {TARGET_STEP_MS} ms: {'met' if out['meets_target'] else 'MISSED'}); "
          f"CPU time {full_cpu_ms:.3f} ms; load average {load}")
    print(f"  scan -> points (de-skew)      {points_ms:.3f} ms")
    print(f"  layer update (vectorised)     {layer_ms:.3f} ms   baseline per-beam loop "
          f"{baseline_ms:.3f} ms   ratio x{out['layer_speedup']:.0f}")
    print(f"  clustering                    {cluster_ms:.3f} ms   without the near-wall relief test "
          f"{cluster_plain_ms:.3f} ms   ratio x{out['wall_relief_cost_ratio']:.2f}")
    print(f"  tracking ({len(tracker)} tracks)           {track_ms:.3f} ms")
    print(f"  costmap rebuild (merge + EDT, only when the layer changed, "
          f"{out['costmap_cells']} cells) {rebuild_ms:.3f} ms; as the stack does it (the static "
          f"field updated near the layer) {union_ms:.3f} ms")
    return out
