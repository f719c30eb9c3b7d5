"""``robotnav bench mapping``: mapping and global localisation against the simulator's truth.

Mapping: ``robotnav map``'s stack drives ``config/missions/lab_map_loop.yaml`` (one loop around the
lab's lower room) in the simulator; figures: of the observed cells, the fraction agreeing with
the true map, built walls within one cell of a true wall, the end-of-loop pose error, loop
closures; with the simulator's default odometry errors (seeds 0, 1 and 2: the end-of-loop error
moves with the drive; ``--quick``: seed 0 only) and once with them raised (wheel slip 4x, a
0.02 rad/s gyro bias). Timing: the mapping stage of the control loop (p50/p99 per
cycle) normalised as ``figure x 64 / reference_ms`` by the heapq A* baseline on the lab
160 x 200 (:func:`robotnav.bench.planning.baseline_astar`, 63.6 ms on the development machine
when quiet), measured in the same run.

Global localisation: 20 random free poses on ``lab`` and on ``maze``; the robot rotates in place
at 0.5 rad/s; scans are ray-cast by the simulator's ray caster (720 beams, 1 % range noise, 1 %
dropouts) at 10 Hz for at most 15 s; the poses are drawn up front from the seed (11 for lab, 12
for maze), each trial's noise from its own stream. Success: converged within 10 cm and 5 degrees; a converged
pose farther off is "wrong"; "ambiguous" and "failed" are the localiser saying it is unsure.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import statistics
import time
import types

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _reference_ms() -> float:
    from robotnav.bench import median_ms
    from robotnav.bench.planning import baseline_astar
    from robotnav.maps.bundled import TASKS, bundled_map_path
    from robotnav.maps.io import load_map
    from robotnav.planning import make_planner

    grid = load_map(bundled_map_path("lab"))
    pg = make_planner("improved", grid, None, 0.23).pg
    start, goal = TASKS["lab"]
    rows = pg.free.astype(bool).tolist()
    s, g = pg.attach(start, "start"), pg.attach(goal, "goal")
    return median_ms(lambda: baseline_astar(rows, s, g), 5)


def _raised(cfg):
    sim = dataclasses.replace(cfg.sim, wheel_slip_std=4 * cfg.sim.wheel_slip_std)
    imu = cfg.drivers.imu
    imu = dataclasses.replace(imu, params=dataclasses.replace(imu.params, gyro_bias_radps=(0.0, 0.0, 0.02)))
    return dataclasses.replace(cfg, sim=sim, drivers=dataclasses.replace(cfg.drivers, imu=imu))


def _mapping_run(cfg, label: str, seed: int = 0) -> dict:
    from robotnav.commands.map import _run_sim
    from robotnav.core.types import Pose2D
    from robotnav.mapping import MappingParams
    from robotnav.mapping.metrics import compare_maps
    from robotnav.runtime.mission_file import load_mission
    from robotnav.runtime.stack import MissionPlan, goals_from

    mf = load_mission(ROOT / "config/missions/lab_map_loop.yaml")
    args = types.SimpleNamespace(world=str(ROOT / "config/maps/lab.yaml"), seed=seed, time_limit=300.0)
    init = Pose2D(*(mf.initial_pose or (1.0, 1.0, 0.0)))
    stack, result, (truth, true_end) = _run_sim(cfg, args, init, MissionPlan(goals_from(mf.waypoints)),
                                                MappingParams())
    st = stack.mapper.stats()
    cmp = compare_maps(stack.mapper.occupancy_grid(), truth)
    e = stack.pose
    stage = result["stage_ms"].get("mapping", {})
    return {"label": label, "seed": seed, "complete": stack.outcome == "reached", "keyframes": st.keyframes,
            "loop_closures": st.loop_closures, "area_m2": round(st.area_m2, 1),
            "agreement": cmp["agreement"], "walls_within_one_cell": cmp["walls_within_one_cell"],
            "end_error_m": round(math.hypot(e.x - true_end.x, e.y - true_end.y), 4),
            "end_yaw_error_rad": round(abs(math.remainder(e.yaw - true_end.yaw, 2 * math.pi)), 4),
            "mapping_ms_p50": stage.get("p50"), "mapping_ms_p99": stage.get("p99"),
            # the cycle waits for the loop-closure worker only when the simulator outruns it (a
            # keyframe is ~1 s apart on the robot, a fraction of that here): included in the p99
            "loop_wait_ms_max": round(stack.mapper.loop_wait_ms_max, 2),
            "loop_wait_ms_total": round(stack.mapper.loop_wait_ms_total, 2),
            "sim_s": result["time_s"], "wall_s": result["wall_s"]}


def trial_poses(truth, n: int, seed: int) -> list[tuple[float, float, float]]:
    """``n`` random true starting poses (x, y, yaw) on a map's free space (clearance > 0.25 m):
    drawn up front, so that the draw does not depend on how the trials go."""
    rng = np.random.default_rng(seed)
    free = np.argwhere(truth.distance.values > 0.25)
    out = []
    for _ in range(n):
        iy, ix = free[rng.integers(len(free))]
        x, y = truth.cell_to_world(ix, iy) + rng.uniform(-0.025, 0.025, 2)
        out.append((float(x), float(y), float(rng.uniform(-math.pi, math.pi))))
    return out


def rotating_scans(rc, pose, seed, n_scans: int = 150):
    """The scans of a robot turning in place at 0.5 rad/s from ``pose`` at 10 Hz: (endpoints in
    base_link, odometry pose, true pose), 720 beams, 1 % range noise, 1 % dropouts, odometry yaw
    noise 0.003 rad per scan (its own random stream: ``seed``)."""
    rng = np.random.default_rng(seed)
    from robotnav.core.types import Pose2D
    ang = np.linspace(-math.pi, math.pi, 720, endpoint=False)
    x, y, th = pose
    for k in range(n_scans):
        yaw = th + 0.05 * k
        odom_yaw = 0.05 * k + 0.003 * rng.standard_normal()
        r = rc.cast((x, y), ang + yaw, 12.0) * (1.0 + 0.01 * rng.standard_normal(ang.size))
        ok = np.isfinite(r) & (rng.random(ang.size) > 0.01)
        pts = np.stack([r[ok] * np.cos(ang[ok]), r[ok] * np.sin(ang[ok])], axis=1)
        yield pts, Pose2D(0.0, 0.0, odom_yaw), Pose2D(x, y, math.remainder(yaw, 2 * math.pi))


def global_trial(gl, rc, pose, seed) -> tuple[str, float, list[float], object]:
    """One trial: ("ok" | "wrong" | "ambiguous" | "failed" | "localising", seconds to the
    outcome, per-scan update ms, the last status)."""
    cost = []
    st, true = None, None
    n = 0
    for pts, odom, true_now in rotating_scans(rc, pose, seed):
        n, true = n + 1, true_now
        t0 = time.perf_counter()
        st = gl.update(pts, odom)
        cost.append((time.perf_counter() - t0) * 1e3)
        if st.state != "localising":
            break
    assert st is not None and true is not None
    if st.state == "converged" and st.pose is not None:
        good = (math.hypot(st.pose.x - true.x, st.pose.y - true.y) <= 0.10
                and abs(math.remainder(st.pose.yaw - true.yaw, 2 * math.pi)) <= math.radians(5))
        return ("ok" if good else "wrong"), 0.1 * n, cost, st
    return st.state, 0.1 * n, cost, st


def _global_trials(name: str, n: int, seed: int) -> dict:
    from robotnav.localization.global_loc import GlobalLocalizer
    from robotnav.maps.bundled import bundled_map_path
    from robotnav.maps.io import load_map
    from robotnav.sim.raycast import RayCaster

    truth = load_map(bundled_map_path(name))
    rc = RayCaster.from_grid(truth)
    outcomes = {"ok": 0, "wrong": 0, "ambiguous": 0, "failed": 0, "localising": 0}
    t_conv, cost, first = [], [], []
    for i, pose in enumerate(trial_poses(truth, n, seed)):
        out, t, c, _ = global_trial(GlobalLocalizer(truth), rc, pose, seed * 1000 + i)
        outcomes[out] += 1
        first.append(c[0])
        cost.extend(c[1:])
        if out == "ok":
            t_conv.append(t)
    return {"map": name, "trials": n, "seed": seed, **outcomes,
            "converged_correct_pct": round(100.0 * outcomes["ok"] / n, 1),
            "time_to_converge_s_p50": round(statistics.median(t_conv), 2) if t_conv else None,
            "time_to_converge_s_max": round(max(t_conv), 2) if t_conv else None,
            "first_scan_ms_p50": round(statistics.median(first), 1),
            "update_ms_p50": round(statistics.median(cost), 2) if cost else None}


def run(quick: bool) -> dict:
    from robotnav.config import load_config

    ref = _reference_ms()
    cfg = load_config(ROOT / "config/sim.yaml")
    maps = [_mapping_run(cfg, "default odometry errors")]
    if not quick:
        # the end-of-loop error moves with the drive: the same loop under other seeds
        maps += [_mapping_run(cfg, f"default odometry errors, seed {s}", s) for s in (1, 2)]
        maps.append(_mapping_run(_raised(cfg), "raised: slip x4, gyro bias 0.02 rad/s"))
    for m in maps:
        for k in ("mapping_ms_p50", "mapping_ms_p99"):
            if m[k] is not None:
                m[k.replace("_ms_", "_norm_")] = round(m[k] * 64.0 / ref, 3)
    print(f"reference: heapq A* on lab 160x200 {ref:.1f} ms (63.6 ms on the quiet development machine)")
    print("| run | complete | keyframes | loop closures | area m2 | agreement | walls within 1 cell | "
          "end error cm | mapping ms p50 / p99 (normalised) | waited for the loop-closure worker, ms max / total |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for m in maps:
        print(f"| {m['label']} | {m['complete']} | {m['keyframes']} | {m['loop_closures']} | {m['area_m2']} | "
              f"{100 * m['agreement']:.1f} % | {100 * m['walls_within_one_cell']:.1f} % | "
              f"{100 * m['end_error_m']:.1f} | {m['mapping_ms_p50']:.2f} / {m['mapping_ms_p99']:.2f} "
              f"({m.get('mapping_norm_p50')} / {m.get('mapping_norm_p99')}) | "
              f"{m['loop_wait_ms_max']:.1f} / {m['loop_wait_ms_total']:.1f} |")
    n = 5 if quick else 20
    glob = [_global_trials("lab", n, 11), _global_trials("maze", n, 12)]
    print("| map | trials | correct (10 cm / 5 deg) | wrong | ambiguous | failed | converge s p50 / max | "
          "update ms p50 (normalised) |")
    print("|---|---|---|---|---|---|---|---|")
    for g in glob:
        g["update_norm_p50"] = round(g["update_ms_p50"] * 64.0 / ref, 3)
        print(f"| {g['map']} | {g['trials']} | {g['ok']} ({g['converged_correct_pct']} %) | {g['wrong']} | "
              f"{g['ambiguous']} | {g['failed'] + g['localising']} | {g['time_to_converge_s_p50']} / "
              f"{g['time_to_converge_s_max']} | {g['update_ms_p50']} ({g['update_norm_p50']}) |")
    return {"reference_heapq_astar_ms": round(ref, 2), "mapping": maps, "global_localisation": glob}
