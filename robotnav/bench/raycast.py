"""``robotnav bench raycast``: a 720-beam scan on the lab map, vectorised caster vs reference.

Both cast the same scans (20 free positions, seeded) against the same grid; the reference is the
per-beam, per-cell Python grid traversal of :func:`robotnav.sim.raycast.reference_ranges`. Also
times a full simulated-lidar scan (per-beam poses from the pose history, moving obstacles,
noise). Target: <= 1 ms per 720-beam scan on the robot-class machine.
"""

from __future__ import annotations

import math
import os
import statistics

import numpy as np

from robotnav.bench import median_ms


def _lab():
    from robotnav.maps.bundled import bundled_map_path
    from robotnav.maps.io import load_map

    return load_map(bundled_map_path("lab"))


def run(quick: bool = False) -> dict:
    from robotnav.sim.raycast import RayCaster, reference_ranges

    grid = _lab()
    caster = RayCaster.from_grid(grid)
    rng = np.random.default_rng(0)
    pts = rng.uniform([0.3, 0.3], [7.7, 9.7], (200, 2))
    pts = pts[grid.is_free(pts, 0.2)][:20]
    angles = np.linspace(-math.pi, math.pi, 720, endpoint=False) + 1e-4
    repeat = 5 if quick else 30
    i = {"k": 0}

    def one():
        p = pts[i["k"] % len(pts)]
        i["k"] += 1
        return caster.cast(p, angles, 12.0)

    fast_ms = median_ms(one, repeat=repeat * len(pts) // 4, warmup=3)
    ref_repeat = 2 if quick else 5
    ref_ms = median_ms(lambda: reference_ranges(grid.blocked, grid.resolution,
                                                (grid.origin.x, grid.origin.y), pts[0], angles, 12.0),
                       repeat=ref_repeat, warmup=0)
    worst = 0.0
    for p in pts:
        got = caster.cast(p, angles, 12.0)
        ref = reference_ranges(grid.blocked, grid.resolution, (0.0, 0.0), p, angles, 12.0)
        fin = np.isfinite(ref)
        worst = max(worst, float(np.max(np.abs(got[fin] - ref[fin]))) if fin.any() else 0.0)
    sim_ms = _sim_scan_ms(repeat)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    out = {
        "beams": 720,
        "vectorised_ms_median": round(fast_ms, 4),
        "reference_ms_median": round(ref_ms, 3),
        "speedup_vs_reference": round(ref_ms / fast_ms, 1),
        "sim_lidar_scan_ms_median": round(sim_ms, 4),
        "max_abs_error_m": worst,
        "target_ms": 1.0,
        "meets_target": fast_ms <= 1.0,
        "load_avg_1min": round(load, 2),
    }
    print(f"720-beam scan, lab map ({len(pts)} positions): vectorised {fast_ms:.3f} ms, "
          f"reference {ref_ms:.1f} ms (x{ref_ms / fast_ms:.0f}), max |error| {worst:.2e} m")
    print(f"full simulated lidar scan (skew, 4 moving obstacles, noise): {sim_ms:.3f} ms")
    print(f"target <= 1 ms: {'met' if fast_ms <= 1.0 else 'MISSED'} (load average {load:.2f})")
    return out


def _sim_scan_ms(repeat: int) -> float:
    from drivers.lidar.sim import SimLidar
    from robotnav.clock import SimClock
    from robotnav.sim.obstacles import Obstacle
    from robotnav.sim.world import RobotSpec, World
    from robotnav.types import Pose2D

    grid = _lab()
    spec = RobotSpec(0.18, "mecanum", 0.0485, 0.095, 0.105, 30.0, 1320)
    obs = [Obstacle("circle", [[0.5, 4.7], [2.4, 4.7]], radius_m=0.25, speed_mps=0.6, mode="pingpong"),
           Obstacle("circle", [[3.2, 6.6], [3.2, 9.5]], radius_m=0.25, speed_mps=1.2, mode="pingpong"),
           Obstacle("circle", [[6.0, 9.6], [6.0, 6.6]], radius_m=0.2, speed_mps=0.3, mode="pingpong"),
           Obstacle("box", [[1.0, 8.0], [3.6, 8.0]], half_x_m=0.3, half_y_m=0.2, speed_mps=0.5)]
    clock = SimClock()
    world = World(grid, spec, Pose2D(1.0, 1.0, 0.3), obstacles=obs)
    world.set_wheel_command([10.0, 12.0, 10.0, 12.0])
    for _ in range(50):
        world.step()
    clock.set(world.t)
    lidar = SimLidar(SimLidar.Params(), clock=clock, world=world, rng=np.random.default_rng(1))
    times = []
    for _ in range(repeat):
        times.append(median_ms(lambda: lidar._measure(world.t - lidar.period_s), repeat=1, warmup=0))
    return statistics.median(times)
