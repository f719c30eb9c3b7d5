"""``robotnav bench loop``: the full stack's control cycle in the simulator, normalised.

One run of ``config/scenarios/lab_dynamic.yaml`` with the default simulation config
(``config/sim.yaml``) at 20 Hz, as fast as the CPU allows: the stack's cycle time (what the robot
runs: sensors, localisation, perception, navigation, safety, motors), each stage's p50/p99, the
overruns of the 50 ms period, the stack's CPU time per cycle (the thread's, so a cycle another
process preempted counts what it cost, not how long it waited: the figure to compare under
load), and the simulator's speed (simulated time / wall time, physics and
ground-truth recorder included). The reference workload (the heapq A* baseline of
``bench planning``) is timed before and after the run; every time is also given normalised to a
machine where the reference takes 64 ms (``figure * 64 / reference_ms``; speeds the other way).
A plan that is due in simulated time but still being computed is waited for between cycles (the
``worker_wait`` stage): the simulator's wait, in the speed but not in the stack's cycle, since on
the robot the planner works through the cycle's sleep and its poll never blocks.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import statistics
import time

import numpy as np

from robotnav.bench import normalised, reference_ms

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "config" / "scenarios" / "lab_dynamic.yaml"
CONFIG = ROOT / "config" / "sim.yaml"
RATE_HZ = 20.0
STACK_STAGES = ("sensors", "localization", "perception", "navigation", "safety", "motors")


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if len(a) else 0.0


def run_mission(rate_hz: float = RATE_HZ, scenario_path=SCENARIO, config_path=CONFIG,
                fused_dwa: bool = True, split_scan_cycles: bool | None = None,
                balance_scan_cycles: bool | None = None) -> tuple[dict, dict]:
    """Run the scenario once; return (the mission's result, per-stage samples in ms).
    ``fused_dwa`` False runs the DWA's numpy reference instead of its compiled kernel;
    ``split_scan_cycles`` and ``balance_scan_cycles`` override the config's ``loop`` keys."""
    from robotnav.config import load_config
    from robotnav.runtime.sim_harness import Mission
    from robotnav.runtime.wiring import build_sim_stack
    from robotnav.sim.scenario import load_scenario

    cfg = load_config(config_path)
    split = cfg.loop.split_scan_cycles if split_scan_cycles is None else split_scan_cycles
    balance = cfg.loop.balance_scan_cycles if balance_scan_cycles is None else balance_scan_cycles
    cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, rate_hz=rate_hz, split_scan_cycles=split,
                                                            balance_scan_cycles=balance))
    scenario = load_scenario(scenario_path, cfg.geometry.footprint_radius_m,
                             unknown_is_occupied=cfg.map.unknown_is_occupied)
    mission = Mission(cfg, scenario)

    cpu_s: list[float] = []  # one mission's cycles (bounded by its time limit)

    def factory(ctx):
        stack = build_sim_stack(ctx)
        stack.navigator.controller.fused = fused_dwa
        cycle = stack.cycle

        def timed(now, stages):  # the thread's CPU time: what the cycle costs, preemption aside
            t = time.thread_time()
            keep_going = cycle(now, stages)
            cpu_s.append(time.thread_time() - t)
            return keep_going

        stack.cycle = timed  # type: ignore[method-assign]  # this instance, this bench run
        return stack

    result = mission.run(factory, mode=cfg.navigation.mode)
    samples = {k: v.values() * 1e3 for k, v in mission.loop.stages.samples.items()}
    samples["loop_cycle"] = mission.loop.cycle_s.values() * 1e3
    samples["stack_cpu"] = np.array(cpu_s) * 1e3
    return result, samples


def run(quick: bool = False) -> dict:
    from robotnav.planning import warm_up

    warm_up()
    load = os.getloadavg()[0]
    ref_before = reference_ms(3 if quick else 5)
    wall0 = time.perf_counter()
    result, samples = run_mission()
    wall = time.perf_counter() - wall0
    ref_after = reference_ms(3 if quick else 5)
    ref = statistics.median([ref_before, ref_after])
    variants = {}
    if not quick:  # the same run with the DWA's numpy reference: an A/B under the same load
        ref_b = reference_ms(5)
        res_b, smp_b = run_mission(fused_dwa=False)
        ref_b = statistics.median([ref_b, reference_ms(5)])
        nav = smp_b.get("navigation", np.zeros(0))
        variants["dwa_numpy_reference"] = {
            "reference_ms": round(ref_b, 3),
            "navigation_ms_p50": round(_pct(nav, 50), 4), "navigation_ms_p99": round(_pct(nav, 99), 4),
            "navigation_ms_p50_normalised": round(normalised(_pct(nav, 50), ref_b), 4),
            "navigation_ms_p99_normalised": round(normalised(_pct(nav, 99), ref_b), 4),
            "same_outcome": all(res_b[k] == result[k] for k in ("reached", "collisions", "time_s",
                                                                 "path_length_m", "end_pose")),
        }
        # loop.split_scan_cycles on: a scan's cycle and the DWA's cycle apart
        variants["split_scan_cycles"] = _variant(split_scan_cycles=True)
        # loop.balance_scan_cycles off: all of a scan's work in its own cycle
        variants["balance_scan_cycles_off"] = _variant(balance_scan_cycles=False)

    period_ms = 1e3 / RATE_HZ
    cycles = len(samples["loop_cycle"])
    # the stack's own cycle: the sum of its stages, cycle by cycle (the harness's recorder is not
    # part of the robot's cycle)
    stack = np.zeros(cycles)
    for name in STACK_STAGES:
        if name in samples and len(samples[name]) == cycles:
            stack += samples[name]
    loop = samples["loop_cycle"]
    sim_s, mission_wall = float(result["time_s"]), float(result["wall_s"])
    rtf = sim_s / max(mission_wall, 1e-9)
    out = {
        "scenario": SCENARIO.stem, "rate_hz": RATE_HZ, "cycles": cycles,
        "reference_ms": round(ref, 3), "reference_ms_before": round(ref_before, 3),
        "reference_ms_after": round(ref_after, 3), "load_average_1min": round(load, 2),
        "cycle_ms_p50": round(_pct(stack, 50), 4), "cycle_ms_p99": round(_pct(stack, 99), 4),
        "cycle_ms_max": round(float(stack.max()) if cycles else 0.0, 4),
        "overruns": int((stack > period_ms).sum()),
        "loop_cycle_ms_p50": round(_pct(loop, 50), 4), "loop_cycle_ms_p99": round(_pct(loop, 99), 4),
        "loop_overruns": int((loop > period_ms).sum()),
        "cycle_cpu_ms_p50": round(_pct(samples["stack_cpu"], 50), 4),
        "cycle_cpu_ms_p99": round(_pct(samples["stack_cpu"], 99), 4),
        "stage_ms": {k: {"p50": round(_pct(v, 50), 4), "p99": round(_pct(v, 99), 4)}
                     for k, v in samples.items() if k not in ("loop_cycle", "stack_cpu")},
        "realtime_factor": round(rtf, 2),
        "sim_time_s": sim_s, "mission_wall_s": mission_wall, "bench_wall_s": round(wall, 3),
        "reached": result["reached"], "collisions": result["collisions"],
        "variants": variants,
    }
    out["cycle_ms_p50_normalised"] = round(normalised(out["cycle_ms_p50"], ref), 4)
    out["cycle_ms_p99_normalised"] = round(normalised(out["cycle_ms_p99"], ref), 4)
    out["cycle_cpu_ms_p50_normalised"] = round(normalised(out["cycle_cpu_ms_p50"], ref), 4)
    out["cycle_cpu_ms_p99_normalised"] = round(normalised(out["cycle_cpu_ms_p99"], ref), 4)
    out["loop_cycle_ms_p50_normalised"] = round(normalised(out["loop_cycle_ms_p50"], ref), 4)
    out["loop_cycle_ms_p99_normalised"] = round(normalised(out["loop_cycle_ms_p99"], ref), 4)
    out["realtime_factor_normalised"] = round(rtf * ref / 64.0, 2)
    out["stage_ms_normalised"] = {k: {q: round(normalised(v, ref), 4) for q, v in d.items()}
                                  for k, d in out["stage_ms"].items()}
    _print(out)
    return out


def _variant(**loop_keys) -> dict:
    """The same mission with ``loop_keys`` overriding the config's, timed the same way."""
    ref = reference_ms(5)
    res, smp = run_mission(**loop_keys)
    ref = statistics.median([ref, reference_ms(5)])
    st = np.zeros(len(smp["loop_cycle"]))
    for name in STACK_STAGES:
        if name in smp and len(smp[name]) == len(st):
            st += smp[name]
    rtf = res["time_s"] / max(res["wall_s"], 1e-9)
    return {
        "reference_ms": round(ref, 3),
        "cycle_ms_p50": round(_pct(st, 50), 4), "cycle_ms_p99": round(_pct(st, 99), 4),
        "cycle_ms_p50_normalised": round(normalised(_pct(st, 50), ref), 4),
        "cycle_ms_p99_normalised": round(normalised(_pct(st, 99), ref), 4),
        "cycle_cpu_ms_p50": round(_pct(smp["stack_cpu"], 50), 4),
        "cycle_cpu_ms_p99": round(_pct(smp["stack_cpu"], 99), 4),
        "overruns": int((st > 1e3 / RATE_HZ).sum()),
        "realtime_factor": round(rtf, 2), "realtime_factor_normalised": round(rtf * ref / 64.0, 2),
        "reached": res["reached"], "collisions": res["collisions"], "time_s": res["time_s"],
        "min_clearance_m": res["min_clearance_m"],
    }


def _print(o: dict) -> None:
    print(f"lab_dynamic at {o['rate_hz']:g} Hz: {o['cycles']} cycles, "
          f"{'reached' if o['reached'] else 'NOT reached'}, collisions {o['collisions']}; "
          f"reference {o['reference_ms']:.1f} ms (before {o['reference_ms_before']:.1f}, after "
          f"{o['reference_ms_after']:.1f}), load average {o['load_average_1min']}")
    print("| figure | raw | normalised (reference 64 ms) |")
    print("|---|---|---|")
    print(f"| stack cycle p50 (ms) | {o['cycle_ms_p50']:.3f} | {o['cycle_ms_p50_normalised']:.3f} |")
    print(f"| stack cycle p99 (ms) | {o['cycle_ms_p99']:.3f} | {o['cycle_ms_p99_normalised']:.3f} |")
    print(f"| stack cycle CPU time p50 / p99 (ms; not preempted) | {o['cycle_cpu_ms_p50']:.3f} / "
          f"{o['cycle_cpu_ms_p99']:.3f} | {o['cycle_cpu_ms_p50_normalised']:.3f} / {o['cycle_cpu_ms_p99_normalised']:.3f} |")
    print(f"| loop cycle p50 (ms, + recorder) | {o['loop_cycle_ms_p50']:.3f} | {o['loop_cycle_ms_p50_normalised']:.3f} |")
    print(f"| loop cycle p99 (ms, + recorder) | {o['loop_cycle_ms_p99']:.3f} | {o['loop_cycle_ms_p99_normalised']:.3f} |")
    for k, d in o["stage_ms"].items():
        n = o["stage_ms_normalised"][k]
        print(f"| {k} p50 / p99 (ms) | {d['p50']:.3f} / {d['p99']:.3f} | {n['p50']:.3f} / {n['p99']:.3f} |")
    print(f"| realtime factor | {o['realtime_factor']:.1f}x | {o['realtime_factor_normalised']:.1f}x |")
    print(f"overruns of the {1e3 / o['rate_hz']:.0f} ms period: stack {o['overruns']}, loop {o['loop_overruns']}")
    v = o["variants"].get("dwa_numpy_reference")
    if v:
        n = o["stage_ms"].get("navigation", {})
        nn = o["stage_ms_normalised"].get("navigation", {})
        print(f"navigation stage with the DWA's numpy reference (same scenario, run after): p50 / p99 "
              f"{v['navigation_ms_p50']:.3f} / {v['navigation_ms_p99']:.3f} ms raw, "
              f"{v['navigation_ms_p50_normalised']:.3f} / {v['navigation_ms_p99_normalised']:.3f} normalised "
              f"(reference {v['reference_ms']:.1f} ms); compiled kernel: {n.get('p50', 0):.3f} / {n.get('p99', 0):.3f} raw, "
              f"{nn.get('p50', 0):.3f} / {nn.get('p99', 0):.3f} normalised; same outcome: {v['same_outcome']}")
    for key, what in (("split_scan_cycles", "loop.split_scan_cycles on"),
                      ("balance_scan_cycles_off", "loop.balance_scan_cycles off")):
        v = o["variants"].get(key)
        if v:
            print(f"{what} (run after, reference {v['reference_ms']:.1f} ms): cycle p50 / p99 "
                  f"{v['cycle_ms_p50']:.3f} / {v['cycle_ms_p99']:.3f} ms raw, {v['cycle_ms_p50_normalised']:.3f} / "
                  f"{v['cycle_ms_p99_normalised']:.3f} normalised, CPU time p50 / p99 {v['cycle_cpu_ms_p50']:.3f} / "
                  f"{v['cycle_cpu_ms_p99']:.3f} ms, overruns {v['overruns']}, "
                  f"{v['realtime_factor']:.1f}x real time ({v['realtime_factor_normalised']:.1f}x normalised), "
                  f"{'reached' if v['reached'] else 'NOT reached'} in {v['time_s']:.2f} s, collisions {v['collisions']}")
