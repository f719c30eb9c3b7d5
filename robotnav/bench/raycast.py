"""``robotnav bench raycast``: ray casting, and what the simulator costs per simulated minute.

1. A 720-beam scan on the lab map: the compiled caster against the reference (the per-beam,
   per-cell Python grid traversal of :func:`robotnav.sim.raycast.reference_ranges`), both on the
   same 20 free positions (seeded). Target: <= 1 ms per scan.
2. A full simulated-lidar revolution at once (per-beam poses from the pose history, 4 moving
   obstacles, noise).
3. The simulator alone over a 60-s mission on ``lab_dynamic``: the harness runs a stack whose
   cycle only reads the three drivers and commands a gentle curve, so the wall time is physics +
   simulated sensors + the harness itself. Target: <= 0.6 s (100x real time). Next to it, the
   same 6000 physics steps with the drivers added one by one (physics, + motors, + IMU, + lidar),
   which says where the time goes. The numba load (once per process) is reported on its own.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib
import statistics
import time

import numpy as np

from robotnav.bench import median_ms

MISSION_S = 60.0
SIM_TARGET_S = 0.6
ROOT = pathlib.Path(__file__).resolve().parents[2]


def _lab():
    from robotnav.maps.bundled import bundled_map_path
    from robotnav.maps.io import load_map

    return load_map(bundled_map_path("lab"))


def run(quick: bool = False) -> dict:
    t0 = time.perf_counter()
    from robotnav.sim.raycast import RayCaster, reference_ranges

    grid = _lab()
    caster = RayCaster.from_grid(grid)  # loads the compiled loops
    load_s = time.perf_counter() - t0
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
    missions = _sim_missions(1 if quick else 3)
    parts = _sim_parts(1 if quick else 3)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    wall = statistics.median(missions)
    out = {
        "beams": 720,
        "compiled_ms_median": round(fast_ms, 4),
        "reference_ms_median": round(ref_ms, 3),
        "speedup_vs_reference": round(ref_ms / fast_ms, 1),
        "sim_lidar_scan_ms_median": round(sim_ms, 4),
        "max_abs_error_m": worst,
        "target_ms": 1.0,
        "meets_target": fast_ms <= 1.0,
        "numba_load_s": round(load_s, 3),
        "sim_60s_wall_s_median": round(wall, 3),
        "sim_60s_wall_s_runs": [round(w, 3) for w in missions],
        "sim_realtime_factor": round(MISSION_S / wall, 1),
        "sim_target_s": SIM_TARGET_S,
        "sim_meets_target": wall <= SIM_TARGET_S,
        "sim_parts_s": {k: round(v, 4) for k, v in parts.items()},
        "load_avg_1min": round(load, 2),
    }
    print(f"720-beam scan, lab map ({len(pts)} positions): compiled {fast_ms:.3f} ms, "
          f"reference {ref_ms:.1f} ms (x{ref_ms / fast_ms:.0f}), max |error| {worst:.2e} m")
    print(f"full simulated lidar scan (skew, 4 moving obstacles, noise): {sim_ms:.3f} ms")
    print(f"target <= 1 ms: {'met' if fast_ms <= 1.0 else 'MISSED'}; numba load {load_s:.2f} s")
    print(f"simulator alone, {MISSION_S:.0f}-s lab_dynamic mission (drivers read, no stack): "
          f"{wall:.3f} s wall (x{MISSION_S / wall:.0f} real time; runs "
          f"{', '.join(f'{w:.3f}' for w in missions)}); target <= {SIM_TARGET_S} s: "
          f"{'met' if wall <= SIM_TARGET_S else 'MISSED'}")
    prev, names = 0.0, list(parts)
    for name in names:
        print(f"  6000 steps with {name:<24s} {parts[name]:.3f} s  (+{parts[name] - prev:.3f} s)")
        prev = parts[name]
    print(f"(load average {load:.2f})")
    return out


def _sim_scan_ms(repeat: int) -> float:
    from drivers.base import DriverDeps
    from drivers.lidar.sim import SimLidar
    from robotnav.core.clock import SimClock
    from robotnav.core.types import Pose2D
    from robotnav.sim.obstacles import Obstacle
    from robotnav.sim.world import RobotSpec, World

    grid = _lab()
    spec = RobotSpec(0.18, "mecanum", 0.0485, 0.095, 0.105, 30.0, 1320)
    obs = [Obstacle("circle", np.array([[0.5, 4.7], [2.4, 4.7]]), radius_m=0.25, speed_mps=0.6, mode="pingpong"),
           Obstacle("circle", np.array([[3.2, 6.6], [3.2, 9.5]]), radius_m=0.25, speed_mps=1.2, mode="pingpong"),
           Obstacle("circle", np.array([[6.0, 9.6], [6.0, 6.6]]), radius_m=0.2, speed_mps=0.3, mode="pingpong"),
           Obstacle("box", np.array([[1.0, 8.0], [3.6, 8.0]]), half_x_m=0.3, half_y_m=0.2, speed_mps=0.5)]
    clock = SimClock()
    world = World(grid, spec, Pose2D(1.0, 1.0, 0.3), obstacles=obs)
    world.set_wheel_command([10.0, 12.0, 10.0, 12.0])
    for _ in range(50):
        world.step()
    clock.set(world.t)
    lidar = SimLidar(SimLidar.Params(), DriverDeps(clock, rng=np.random.default_rng(1), world=world))
    times = []
    for _ in range(repeat):
        times.append(median_ms(lambda: lidar._measure(world.t - lidar.period_s), repeat=1, warmup=0))
    return statistics.median(times)


class _ReadDriversStack:
    """A stack that only reads the drivers and drives a gentle curve: the simulator's own cost."""

    def __init__(self, ctx) -> None:
        from robotnav.control.kinematics import kinematics_for
        from robotnav.core.types import Twist2D

        g = ctx.config.geometry
        kin = kinematics_for(ctx.config.drive, g.wheel_radius_m, g.lx_m, g.ly_m)
        self.ctx = ctx
        self.finished = False
        self.wheels = kin.inverse(Twist2D(0.15, 0.0, 0.5))
        self.scans = self.samples = 0
        self._last = None

    def cycle(self, now: float, stages) -> bool:
        with stages("sensors"):
            self.ctx.motors.latest_state()
            self.samples += len(self.ctx.imu.read_samples())
            scan = self.ctx.lidar.latest_scan()
        if scan is not None and scan.stamp != self._last:
            self._last = scan.stamp
            self.scans += 1
        self.ctx.motors.command(self.wheels)
        return True


def _mission_setup():
    from robotnav.config import load_config
    from robotnav.core import resources
    from robotnav.sim.scenario import load_scenario

    cfg = load_config(resources.resolve("config", "sim"))
    sc = load_scenario(resources.resolve("scenario", "lab_dynamic"), cfg.geometry.footprint_radius_m)
    return cfg, dataclasses.replace(sc, time_limit_s=MISSION_S)


def _sim_missions(repeat: int) -> list[float]:
    from robotnav.runtime.sim_harness import Mission

    cfg, sc = _mission_setup()
    walls = []
    for _ in range(repeat):
        m = Mission(cfg, sc)
        t0 = time.perf_counter()
        m.run(_ReadDriversStack)
        walls.append(time.perf_counter() - t0)
    return walls


def _sim_parts(repeat: int) -> dict[str, float]:
    from robotnav.runtime.sim_harness import Mission

    cfg, sc = _mission_setup()
    wheels = [5.0, 6.0, 5.0, 6.0]
    out = {}
    for parts in ((), ("motors",), ("motors", "imu"), ("motors", "imu", "lidar")):
        walls = []
        for _ in range(repeat):
            m = Mission(cfg, sc)
            w = m.world
            for name in parts:
                getattr(m, name).open()
            t0 = time.perf_counter()
            for i in range(int(MISSION_S / w.dt_s)):
                m.clock.sleep_until(w.t + w.dt_s)
                w.step()
                if i % 5 == 0:
                    (m.motors.command if parts else w.set_wheel_command)(wheels)
            walls.append(time.perf_counter() - t0)
            for name in parts:
                getattr(m, name).close()
        out["physics" + "".join(f" + {p}" for p in parts)] = statistics.median(walls)
    return out
