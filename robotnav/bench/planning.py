"""``robotnav bench planning``: speed and quality of the global planners.

Speed: ``astar`` and ``improved`` (with smoothing) on ``lab`` at 0.05 m (160 x 200) and resampled
to 0.025 m (320 x 400), against a plain heapq 8-connected A* written here (same graph: free cells,
no corner cutting), all in one run; medians and ratios. Also the improved planner run as plain
Python (numba disabled, in a subprocess), the cost of preparing a grid (``make_planner``), and
the numba start-up cost (cold compile and cached load, each in a fresh subprocess).

Quality (paper Tables 1 and 3): astar against improved on every bundled map's canonical task.
"""

from __future__ import annotations

import heapq
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from typing import Any

from robotnav.bench import median_ms
from robotnav.maps.bundled import TASKS, bundled_map_path
from robotnav.maps.io import load_map
from robotnav.maps.resample import resampled
from robotnav.planning import make_planner, warm_up
from robotnav.planning.base import steps_within
from robotnav.planning.params import PlannerParams

INFLATION_RADIUS_M = 0.23  # footprint 0.18 m + margin 0.05 m (config/sim.yaml)
TARGET_160_MS = 10.0
TARGET_320_MS = 40.0
STEPS_WITHIN_TARGET = 0.90  # of the improved search's steps within [l_min, l_max] (eq. 4)


def baseline_astar(free_rows: list[list[bool]], start: tuple[int, int], goal: tuple[int, int]) -> float:
    """Plain 8-connected A* with heapq, Euclidean heuristic; returns the cost in cells."""
    ny, nx = len(free_rows), len(free_rows[0])
    gx, gy = goal
    moves = [(1, 0, 1.0), (-1, 0, 1.0), (0, 1, 1.0), (0, -1, 1.0),
             (1, 1, math.sqrt(2)), (1, -1, math.sqrt(2)), (-1, 1, math.sqrt(2)), (-1, -1, math.sqrt(2))]
    g = {start: 0.0}
    closed = set()
    heap = [(math.hypot(start[0] - gx, start[1] - gy), 0.0, start)]
    while heap:
        _, gc, cur = heapq.heappop(heap)
        if cur == goal:
            return gc
        if cur in closed:
            continue
        closed.add(cur)
        cx, cy = cur
        for dx, dy, cost in moves:
            x, y = cx + dx, cy + dy
            if not (0 <= x < nx and 0 <= y < ny) or not free_rows[y][x]:
                continue
            if dx and dy and not (free_rows[cy][x] and free_rows[y][cx]):
                continue
            ng = gc + cost
            if ng < g.get((x, y), math.inf):
                g[(x, y)] = ng
                heapq.heappush(heap, (ng + math.hypot(x - gx, y - gy), ng, (x, y)))
    return math.inf


_PURE_PY = r"""
import json, statistics, sys, time
from robotnav.maps.bundled import TASKS, bundled_map_path
from robotnav.maps.io import load_map
from robotnav.maps.resample import resampled
from robotnav.planning import make_planner
res, repeat, radius = float(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
grid = load_map(bundled_map_path("lab"))
if res != grid.resolution:
    grid = resampled(grid, res)
p = make_planner("improved", grid, None, radius)
s, g = TASKS["lab"]
times = []
for _ in range(repeat):
    t0 = time.perf_counter(); p.plan(s, g); times.append((time.perf_counter() - t0) * 1e3)
print(json.dumps(statistics.median(times)))
"""

_STARTUP = r"""
import json, time
t0 = time.perf_counter()
from robotnav.maps.bundled import TASKS, bundled_map_path
from robotnav.maps.io import load_map
from robotnav.planning import make_planner
grid = load_map(bundled_map_path("lab"))
t1 = time.perf_counter()
for name in ("astar", "improved"):
    make_planner(name, grid, None, 0.23).plan(*TASKS["lab"])
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_plans_s": t2 - t1}))
"""


def _subprocess_json(code: str, args: list[str], env_extra: dict) -> Any:
    env = dict(os.environ, **env_extra)
    out = subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True,
                         text=True, timeout=600, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _speed(quick: bool) -> dict:
    repeat = 5 if quick else 21
    lab = load_map(bundled_map_path("lab"))
    start, goal = TASKS["lab"]
    out = {}
    for grid in (lab, resampled(lab, 0.025)):
        ny, nx = grid.shape
        out[f"{nx}x{ny}"] = _speed_on(grid, start, goal, repeat)
    if not quick:
        for key, res in (("160x200", 0.05), ("320x400", 0.025)):
            out[key]["improved_pure_python_ms"] = _subprocess_json(
                _PURE_PY, [str(res), "3", str(INFLATION_RADIUS_M)], {"NUMBA_DISABLE_JIT": "1"})
        with tempfile.TemporaryDirectory() as cache:
            cold = _subprocess_json(_STARTUP, [], {"NUMBA_CACHE_DIR": cache})
            warm = _subprocess_json(_STARTUP, [], {"NUMBA_CACHE_DIR": cache})
        out["numba_startup"] = {"cold_compile_first_plans_s": cold["first_plans_s"],
                                "cached_first_plans_s": warm["first_plans_s"],
                                "import_s": warm["import_s"]}
    return out


def _speed_on(grid, start, goal, repeat: int) -> dict:
    astar = make_planner("astar", grid, None, INFLATION_RADIUS_M)
    improved = make_planner("improved", grid, None, INFLATION_RADIUS_M)
    pg = improved.pg
    rows = pg.free.astype(bool).tolist()
    s_cell, g_cell = pg.attach(start, "start"), pg.attach(goal, "goal")
    base_cost = baseline_astar(rows, s_cell, g_cell)
    ours = astar.plan(start, goal)
    # same graph, same optimum (between the start and goal cells)
    check = abs(base_cost * grid.resolution - _cell_cost(ours, pg)) < 1e-6
    t_base = median_ms(lambda: baseline_astar(rows, s_cell, g_cell), max(3, repeat // 3))
    t_astar = median_ms(lambda: astar.plan(start, goal), repeat)
    t_impr = median_ms(lambda: improved.plan(start, goal), repeat)
    t_prep = median_ms(lambda: make_planner("improved", grid.with_occupied(grid.occupied), None,
                                            INFLATION_RADIUS_M), max(3, repeat // 2))
    return {"baseline_heapq_ms": t_base, "astar_ms": t_astar, "improved_smoothed_ms": t_impr,
            "make_planner_ms": t_prep, "astar_vs_baseline": t_base / t_astar,
            "improved_vs_baseline": t_base / t_impr, "baseline_cost_matches_astar": check}


def _cell_cost(result, pg) -> float:
    """Length (m) of the astar path between the first and last cell centres."""
    import numpy as np

    raw = result.raw_points
    centres = raw[1:-1] if len(raw) > 2 else raw
    return float(np.sum(np.hypot(*np.diff(centres, axis=0).T)))


def _quality(quick: bool) -> dict:
    repeat = 3 if quick else 11
    params = PlannerParams()
    out = {}
    for name, (start, goal) in TASKS.items():
        grid = load_map(bundled_map_path(name))
        row: dict[str, Any] = {planner: _quality_of(planner, grid, params, start, goal, repeat)
                               for planner in ("astar", "improved")}
        a, b = row["astar"], row["improved"]
        row["turning_points_reduction"] = 1 - b["turning_points"] / max(a["turning_points"], 1)
        row["path_nodes_reduction"] = 1 - b["path_nodes"] / max(a["path_nodes"], 1)
        row["time_reduction"] = 1 - b["plan_time_ms"] / a["plan_time_ms"]
        row["length_vs_8conn_optimum"] = b["length_m"] / a["length_m"] - 1
        row["targets_met"] = {
            "turning_points_-40%": row["turning_points_reduction"] >= 0.40,
            "path_nodes_-30%": row["path_nodes_reduction"] >= 0.30,
            "length_<=+2%": row["length_vs_8conn_optimum"] <= 0.02,
            "min_clearance_>=_inflation": b["min_clearance_m"] >= INFLATION_RADIUS_M,
            "steps_in_[l_min,l_max]_>=90%": b["steps_within_bounds"] >= STEPS_WITHIN_TARGET,
            "no_fallback": not b["fallback"],
        }
        out[name] = row
    return out


def _quality_of(planner: str, grid, params, start, goal, repeat: int) -> dict:
    p = make_planner(planner, grid, params, INFLATION_RADIUS_M)
    r = p.plan(start, goal)
    m: dict[str, Any] = r.metrics.as_dict()
    m["plan_time_ms"] = median_ms(lambda: p.plan(start, goal), repeat)
    m["key_points"] = len(r.path.key_points)
    m["fallback"] = r.fallback
    m["steps"] = len(r.step_lengths_m)
    m["steps_within_bounds"] = steps_within(r.step_lengths_m, params)
    return m


def _print_speed(sp: dict) -> None:
    print("\nSpeed, lab map (medians, ms; ratio = baseline / planner)")
    print("| grid | heapq A* baseline | astar | improved + Bézier | astar ratio | improved ratio | target | make_planner |")
    print("|---|---|---|---|---|---|---|---|")
    for key, target in (("160x200", TARGET_160_MS), ("320x400", TARGET_320_MS)):
        r = sp[key]
        ok = "met" if r["improved_smoothed_ms"] <= target and r["improved_vs_baseline"] >= 3 else "MISSED"
        print(f"| {key} | {r['baseline_heapq_ms']:.1f} | {r['astar_ms']:.2f} | {r['improved_smoothed_ms']:.2f} "
              f"| {r['astar_vs_baseline']:.1f}x | {r['improved_vs_baseline']:.1f}x | <= {target:g} ms, >= 3x: {ok} "
              f"| {r['make_planner_ms']:.2f} |")
    for key in ("160x200", "320x400"):
        if "improved_pure_python_ms" in sp[key]:
            print(f"improved as plain Python (NUMBA_DISABLE_JIT=1), {key}: {sp[key]['improved_pure_python_ms']:.0f} ms")
    if "numba_startup" in sp:
        s = sp["numba_startup"]
        print(f"numba: first plans {s['cold_compile_first_plans_s']:.2f} s with a cold cache (compile), "
              f"{s['cached_first_plans_s']:.2f} s from the cache; imports {s['import_s']:.2f} s")
    if not all(sp[k]["baseline_cost_matches_astar"] for k in ("160x200", "320x400")):
        print("WARNING: the baseline's cost differs from astar's")


def _print_quality(q: dict) -> None:
    print("\nTable 1 style: time and nodes (medians; nodes = search nodes on the path)")
    print("| map | planner | time (ms) | expanded nodes | path nodes | key points | time reduction | node reduction |")
    print("|---|---|---|---|---|---|---|---|")
    for name, row in q.items():
        a, b = row["astar"], row["improved"]
        print(f"| {name} | astar | {a['plan_time_ms']:.2f} | {a['expanded_nodes']} | {a['path_nodes']} | {a['key_points']} | - | - |")
        print(f"| {name} | improved | {b['plan_time_ms']:.2f} | {b['expanded_nodes']} | {b['path_nodes']} | {b['key_points']} "
              f"| {row['time_reduction']:.1%} | {row['path_nodes_reduction']:.1%} |")
    print("\nTable 3 style: path quality (improved = adaptive step + key points + Bézier)")
    print("| map | planner | turning points | length (m) | total turn (rad) | max curvature (1/m) | min clearance (m) |")
    print("|---|---|---|---|---|---|---|")
    for name, row in q.items():
        for planner in ("astar", "improved"):
            m = row[planner]
            print(f"| {name} | {planner} | {m['turning_points']} | {m['length_m']:.2f} | {m['total_turn_rad']:.2f} "
                  f"| {m['max_curvature_inv_m']:.1f} | {m['min_clearance_m']:.3f} |")
    print(f"\nTargets (inflation radius {INFLATION_RADIUS_M} m)")
    print("| map | turning points | path nodes | length vs 8-connected optimum | min clearance >= radius "
          "| steps in [l_min, l_max] | fallback |")
    print("|---|---|---|---|---|---|---|")
    for name, row in q.items():
        t = row["targets_met"]
        b = row["improved"]
        flag = {True: "met", False: "MISSED"}
        print(f"| {name} | -{row['turning_points_reduction']:.0%} ({flag[t['turning_points_-40%']]}) "
              f"| -{row['path_nodes_reduction']:.0%} ({flag[t['path_nodes_-30%']]}) "
              f"| {row['length_vs_8conn_optimum']:+.2%} ({flag[t['length_<=+2%']]}) "
              f"| {b['min_clearance_m']:.3f} m ({flag[t['min_clearance_>=_inflation']]}) "
              f"| {b['steps_within_bounds']:.1%} of {b['steps']} ({flag[t['steps_in_[l_min,l_max]_>=90%']]}) "
              f"| {'USED' if b['fallback'] else 'no'} |")


def run(quick: bool) -> dict:
    t0 = time.perf_counter()
    warm_up()
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    print(f"load average (1 min) at start: {load:.2f} on {os.cpu_count()} cores")
    sp = _speed(quick)
    _print_speed(sp)
    q = _quality(quick)
    _print_quality(q)
    print(f"\n(bench planning took {time.perf_counter() - t0:.1f} s)")
    return {"speed": sp, "quality": q, "load_avg_1min": load}
