"""The paper's Table 3 on our benchmark: every bundled scenario in all four modes over 10 seeds.

Prints reached fraction, collisions, turning points of the driven path, smoothness (max
curvature), path length, time, min clearance and end error per scenario and mode, the loop's
timing, and checks the issue's targets.

A run *arrives* when it reached the goal without a collision: a run that drove through a walker
to the goal has not succeeded. The issue's comparison with ``astar`` is over the scenarios where
both modes arrive, each mode's figures averaged over its arriving runs (``*_arrived`` in the
table). The old comparison, which counted a colliding run that reached the goal, is printed
beside it so the two can be told apart. Writes ``out/bench_nav.json`` and one plot per scenario
comparing the modes' driven paths (like the paper's Fig. 15).
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import math
import multiprocessing as mp
import pathlib
import statistics

from robotnav.core import resources
from robotnav.navigation.params import NavMode

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENARIOS = ("lab_static", "lab_dynamic", "paper_trap", "corridor_crossing", "corridor_oncoming", "unmapped_box")
MODES: tuple[NavMode, ...] = ("astar", "improved", "dwa", "hybrid")
OUT = ROOT / "out"


def _one(job: tuple[str, NavMode, int]) -> dict:
    scenario, mode, seed = job
    import logging

    logging.disable(logging.CRITICAL)  # a benchmark run prints its table, not its log
    from robotnav.config import load_config
    from robotnav.runtime.sim_harness import Mission
    from robotnav.runtime.wiring import build_sim_stack
    from robotnav.sim.scenario import load_scenario

    cfg = load_config(resources.resolve("config", "sim"))
    sc = load_scenario(resources.resolve("scenario", scenario), cfg.geometry.footprint_radius_m)
    m = Mission(cfg, sc, seed=seed)
    r = m.run(build_sim_stack, mode=mode)
    keep = ("scenario", "mode", "seed", "reached", "collisions", "turning_points", "total_turn_rad",
            "max_curvature_inv_m", "path_length_m", "time_s", "min_clearance_m", "end_error_m", "cycle_ms_p50", "cycle_ms_p99",
            "overruns", "wall_s", "safety_stops", "stack_outcome", "loc_rmse_m")
    out = {k: r.get(k) for k in keep}
    out["xy"] = m.recorder.driven_xy()[::5].round(3).tolist()
    return out


def _mean(v):
    v = [x for x in v if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return statistics.fmean(v) if v else float("nan")


def summarise(runs: list[dict]) -> dict:
    table = {}
    for sc in SCENARIOS:
        for mode in MODES:
            rs = [r for r in runs if r["scenario"] == sc and r["mode"] == mode]
            if not rs:
                continue
            ok = [r for r in rs if r["reached"]]
            arrived = [r for r in ok if r["collisions"] == 0]
            table[f"{sc}/{mode}"] = {
                "runs": len(rs), "reached": len(ok) / len(rs), "arrived": len(arrived) / len(rs),
                "collisions": sum(r["collisions"] for r in rs),
                "turning_points": _mean([r["turning_points"] for r in ok]),
                "total_turn_rad": _mean([r["total_turn_rad"] for r in ok]),
                "max_curvature_inv_m": _mean([r["max_curvature_inv_m"] for r in ok]),
                "path_length_m": _mean([r["path_length_m"] for r in ok]),
                "time_s": _mean([r["time_s"] for r in ok]),
                "min_clearance_m": min(r["min_clearance_m"] for r in rs),
                "end_error_m": _mean([r["end_error_m"] for r in ok]),
                "cycle_ms_p50": _mean([r["cycle_ms_p50"] for r in rs]),
                "cycle_ms_p99_max": max(r["cycle_ms_p99"] for r in rs),
                "overruns": sum(r["overruns"] for r in rs),
                # over the runs that arrived (reached, no collision): the issue's comparison
                "turning_points_arrived": _mean([r["turning_points"] for r in arrived]),
                "total_turn_rad_arrived": _mean([r["total_turn_rad"] for r in arrived]),
                "path_length_m_arrived": _mean([r["path_length_m"] for r in arrived]),
            }
    return table


def _sums(table: dict, arrive: str, suffix: str) -> tuple[list[str], dict[str, tuple[float, float]]]:
    """The scenarios where both hybrid and astar have a run that ``arrive``s ("arrived" or
    "reached") and, over them, each figure (with ``suffix``) summed as (hybrid, astar)."""
    both = [sc for sc in SCENARIOS if table.get(f"{sc}/astar", {}).get(arrive, 0) > 0
            and table.get(f"{sc}/hybrid", {}).get(arrive, 0) > 0]
    sums = {k: (sum(table[f"{sc}/hybrid"][k + suffix] for sc in both), sum(table[f"{sc}/astar"][k + suffix] for sc in both))
            for k in ("turning_points", "total_turn_rad", "path_length_m")}
    return both, sums


def targets(table: dict) -> dict:
    checks = {}
    for sc in SCENARIOS:
        h = table.get(f"{sc}/hybrid")
        a = table.get(f"{sc}/astar")
        if h is None:
            continue
        checks[f"{sc}: hybrid reaches 100%, 0 collisions"] = h["reached"] == 1.0 and h["collisions"] == 0
        if a and a["arrived"] > 0 and h["arrived"] > 0:
            checks[f"{sc}: hybrid turning points <= 50% of astar"] = \
                h["turning_points_arrived"] <= 0.5 * a["turning_points_arrived"]
            checks[f"{sc}: hybrid path no longer than astar"] = h["path_length_m_arrived"] <= a["path_length_m_arrived"]
    both_reached, old = _sums(table, "reached", "")
    if both_reached:
        print(f"  counting runs that collided on the way (not the target's comparison), over "
              f"{', '.join(both_reached)}: turning points hybrid {old['turning_points'][0]:.1f}, astar "
              f"{old['turning_points'][1]:.1f}; total turn {old['total_turn_rad'][0]:.2f} / {old['total_turn_rad'][1]:.2f} rad; "
              f"length {old['path_length_m'][0]:.2f} / {old['path_length_m'][1]:.2f} m")
    both, new = _sums(table, "arrived", "_arrived")
    if both:
        (tp_h, tp_a), (turn_h, turn_a), (len_h, len_a) = new["turning_points"], new["total_turn_rad"], new["path_length_m"]
        print(f"  where both arrive (reached, no collision), over {', '.join(both)}: "
              f"total turn hybrid {turn_h:.2f} rad, astar {turn_a:.2f} rad")
        checks[f"all scenarios both arrive: hybrid turning points {tp_h:.1f} <= 50% of astar {tp_a:.1f}"] = tp_h <= 0.5 * tp_a
        checks[f"all scenarios both arrive: hybrid length {len_h:.2f} m <= astar {len_a:.2f} m"] = len_h <= len_a
    d = table.get("paper_trap/dwa")
    if d is not None:
        checks["paper_trap: dwa fails, hybrid succeeds"] = d["reached"] == 0.0 and table["paper_trap/hybrid"]["reached"] == 1.0
    return checks


def _fmt(v, spec=".2f"):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def print_table(table: dict) -> None:
    print("| scenario | mode | reached | arrived | collisions | turning points | total turn (rad) | smooth (max curvature 1/m) "
          "| path length (m) | time (s) | min clearance (m) | end error (cm) | cycle p50 / p99 (ms) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for key, r in table.items():
        sc, mode = key.split("/")
        print(f"| {sc} | {mode} | {r['reached'] * 100:.0f}% | {r['arrived'] * 100:.0f}% | {r['collisions']} | {_fmt(r['turning_points'], '.1f')} "
              f"| {_fmt(r['total_turn_rad'], '.2f')} | {_fmt(r['max_curvature_inv_m'], '.1f')} | {_fmt(r['path_length_m'])} | {_fmt(r['time_s'], '.1f')} "
              f"| {_fmt(r['min_clearance_m'], '.3f')} | {_fmt(r['end_error_m'] * 100, '.1f')} "
              f"| {_fmt(r['cycle_ms_p50'])} / {_fmt(r['cycle_ms_p99_max'])} |")


def plot(runs: list[dict], scenario: str, out: pathlib.Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from robotnav.config import load_config
    from robotnav.sim.scenario import load_scenario

    cfg = load_config(resources.resolve("config", "sim"))
    sc = load_scenario(resources.resolve("scenario", scenario), cfg.geometry.footprint_radius_m)
    g = sc.map
    o = g.origin
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.imshow(np.where(g.blocked, 0.15, 1.0), origin="lower", cmap="gray", vmin=0, vmax=1,
              extent=(o.x, o.x + g.width_m, o.y, o.y + g.height_m), interpolation="nearest")
    colours = {"astar": "tab:orange", "improved": "tab:green", "dwa": "tab:purple", "hybrid": "tab:red"}
    for mode in MODES:
        rs = [r for r in runs if r["scenario"] == scenario and r["mode"] == mode]
        if rs:
            xy = np.array(min(rs, key=lambda r: r["seed"])["xy"])
            ax.plot(xy[:, 0], xy[:, 1], color=colours[mode], lw=2 if mode == "hybrid" else 1.3, label=mode)
    ax.plot(*sc.start.as_array()[:2], "ko", label="start")
    ax.plot(*sc.goal_xy, "y*", ms=14, mec="k", label="goal")
    ax.set_title(f"{scenario}: driven paths by mode")
    ax.set_aspect("equal")
    ax.legend(loc="best", fontsize=8)
    fig.savefig(out, dpi=90, bbox_inches="tight")
    plt.close(fig)


def run(quick: bool = False) -> dict:
    from robotnav.sim.scenario import load_scenario  # noqa: F401  (fail early on a broken install)

    seeds = 2 if quick else 10
    base = {}
    import yaml

    for sc in SCENARIOS:
        base[sc] = int(yaml.safe_load(resources.resolve("scenario", sc).read_text()).get("seed", 0))
    jobs = [(sc, mode, base[sc] + i) for sc in SCENARIOS for mode in MODES for i in range(seeds)]
    # the longest runs first, so the two workers finish together
    jobs.sort(key=lambda j: (j[1] != "dwa", j[1] in ("astar", "improved")))
    # a ProcessPoolExecutor's workers are not daemonic, so each run's navigator can fork its
    # planner process as it does on the robot
    with cf.ProcessPoolExecutor(max_workers=2, mp_context=mp.get_context("spawn")) as pool:
        runs = list(pool.map(_one, jobs, chunksize=1))
    table = summarise(runs)
    print_table(table)
    checks = targets(table)
    for name, ok in checks.items():
        print(f"  [{'met' if ok else 'MISSED'}] {name}")
    OUT.mkdir(exist_ok=True)
    for sc in SCENARIOS:
        plot(runs, sc, OUT / f"bench_nav_{sc}.png")
    (OUT / "bench_nav.json").write_text(json.dumps({"table": table, "targets": checks,
                                                    "runs": [{k: v for k, v in r.items() if k != "xy"} for r in runs]},
                                                   indent=1))
    print(f"wrote {OUT / 'bench_nav.json'} and {OUT}/bench_nav_<scenario>.png")
    return {"table": table, "targets": checks}
