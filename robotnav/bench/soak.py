"""``robotnav bench soak --hours H``: memory of the full stack over a long looping patrol.

The lab patrol of ``config/missions/lab_patrol.yaml`` (there and back, forever) with the people of
``config/scenarios/lab_dynamic.yaml`` walking through the lab, in the simulator as fast as the
CPU allows, for ``H`` simulated hours. Resident memory of this process (``/proc/self/statm``; the
planner's forked process is not counted) is read after 5 simulated minutes (``rss_mb_start``:
imports, compiled kernels, caches and ring buffers are all in place by then), every simulated
10 minutes, and in the last simulated second (``rss_mb_end``, before the run is scored;
``rss_mb_after_scoring`` after); ``rss_growth_mb`` = end - start. Target: <= 2 MB over 2 hours.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import time

from robotnav.bench import reference_ms

ROOT = pathlib.Path(__file__).resolve().parents[2]
MISSION = ROOT / "config" / "missions" / "lab_patrol.yaml"
SCENARIO = ROOT / "config" / "scenarios" / "lab_dynamic.yaml"
CONFIG = ROOT / "config" / "sim.yaml"
START_AFTER_S = 300.0
SAMPLE_EVERY_S = 600.0
HISTORY_CYCLES = 2000  # the recorder's window: full long before rss_mb_start


def rss_mb() -> float:
    """Resident set size of this process, MB."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2 ** 20


def _nbytes(obj) -> int:
    """Bytes of the numpy arrays among ``obj``'s attributes (a Path's points, key points...)."""
    import numpy as np

    return sum(v.nbytes for v in vars(obj).values() if isinstance(v, np.ndarray)) if hasattr(obj, "__dict__") else 0


def run(quick: bool = False, hours: float = 2.0) -> dict:
    from robotnav.config import load_config
    from robotnav.core.types import Pose2D
    from robotnav.runtime.mission_file import load_mission
    from robotnav.runtime.sim_harness import Mission
    from robotnav.runtime.stack import MissionPlan, goals_from
    from robotnav.runtime.wiring import Drivers, build_stack
    from robotnav.sim.scenario import load_scenario

    cfg = load_config(CONFIG)
    patrol = load_mission(MISSION)
    start = Pose2D(*(patrol.initial_pose or (0.0, 0.0, 0.0)))
    duration_s = hours * 3600.0
    scenario = load_scenario(SCENARIO, cfg.geometry.footprint_radius_m,
                             unknown_is_occupied=cfg.map.unknown_is_occupied)
    first = patrol.waypoints[0]
    scenario = dataclasses.replace(scenario, name="lab_patrol_soak", start=start,
                                   goal_xy=(float(first[0]), float(first[1])), goal_yaw=None,
                                   time_limit_s=duration_s)
    mission = Mission(cfg, scenario, history_cycles=HISTORY_CYCLES)
    goals = goals_from(patrol.waypoints)
    stacks = []

    def factory(ctx):
        stack = build_stack(ctx.config, ctx.map, Drivers(ctx.lidar, ctx.imu, ctx.motors),
                            initial_pose=ctx.start, t0=ctx.clock.now(),
                            mission=MissionPlan(goals, loop=True), deterministic=True)
        stacks.append(stack)
        return stack

    samples: list[tuple[float, float]] = []
    state: dict[str, float | None] = {"next": START_AFTER_S, "wall0": time.perf_counter(), "end": None}

    def progress(m) -> None:
        t = m.clock.now()
        if state["end"] is None and t >= duration_s - 1.5:  # the last cycles, before any scoring
            state["end"] = rss_mb()
        nxt, wall0_ = state["next"], state["wall0"]
        if nxt is not None and wall0_ is not None and t >= nxt:
            samples.append((round(t, 1), round(rss_mb(), 2)))
            state["next"] = START_AFTER_S + SAMPLE_EVERY_S * len(samples)
            print(f"  sim {t / 60:6.1f} min  rss {samples[-1][1]:7.2f} MB  wall "
                  f"{time.perf_counter() - wall0_:7.1f} s", flush=True)

    ref_before = reference_ms(3)
    wall0 = time.perf_counter()
    result = mission.run(factory, progress=progress, progress_every_s=1.0)
    wall = time.perf_counter() - wall0
    after_scoring = rss_mb()
    end_sample = state["end"]
    end = end_sample if end_sample is not None else after_scoring
    ref = (ref_before + reference_ms(3)) / 2
    stack = stacks[0]
    start_mb = samples[0][1] if samples else float("nan")
    out = {
        "hours": hours, "sim_time_s": result["time_s"], "wall_s": round(wall, 1),
        "rss_mb_start": start_mb, "rss_mb_end": round(end, 2),
        "rss_growth_mb": round(end - start_mb, 2), "rss_mb_series": samples,
        "rss_mb_after_scoring": round(after_scoring, 2),
        "control_cycles": result["control_cycles"], "collisions": result["collisions"],
        "goals_started": stack.goals_started, "stack_outcome": result["stack_outcome"],
        # what the navigator keeps of every applied path (helper H2 bounds it): count and array MB
        "navigator_paths": len(getattr(stack.navigator, "paths", ())),
        "navigator_paths_mb": round(sum(_nbytes(p) for p in getattr(stack.navigator, "paths", ())) / 2 ** 20, 3),
        "realtime_factor": round(result["time_s"] / max(result["wall_s"], 1e-9), 2),
        "reference_ms": round(ref, 2),
    }
    out["realtime_factor_normalised"] = round(out["realtime_factor"] * ref / 64.0, 2)
    print(f"patrol {hours:g} h simulated in {wall:.0f} s ({out['realtime_factor']:.1f}x real time, "
          f"{out['realtime_factor_normalised']:.1f}x normalised): rss {start_mb:.2f} MB after 5 min, "
          f"{end:.2f} MB at the end, growth {out['rss_growth_mb']:+.2f} MB (target <= 2 MB over 2 h); "
          f"collisions {out['collisions']}; the navigator holds {out['navigator_paths']} paths "
          f"({out['navigator_paths_mb']:.2f} MB of arrays)")
    return out
