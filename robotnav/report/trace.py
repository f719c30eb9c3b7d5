"""What a run did, in the map frame, as plain arrays: the input of the plot and the animation.

A :class:`RunTrace` is built from a finished simulated mission (:func:`trace_from_mission`) or
from a recorded MCAP file (``robotnav report``). Times are seconds on the run's clock; poses are
``t_s, x_m, y_m, yaw_rad`` rows. Everything is bounded by whoever builds it: the plot never
needs more than the per-cycle poses, a capped plan history and the people's tracks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from robotnav.maps.grid import OccupancyGrid


@dataclass
class RunTrace:
    """Conventions: ``plans`` in time order, ``plans[0]`` the first plan; ``people[i]`` in time
    order; in each ``dwa`` entry the chosen candidate comes first and only admissible candidates
    are listed (an empty list: the DWA found none, or did not run then). ``scans`` and ``dwa``
    are animation frames: a few hundred at most, not one per cycle."""

    grid: OccupancyGrid | None        # the static map (robotnav.maps.grid.OccupancyGrid)
    truth: np.ndarray                 # (N,4) t_s, x_m, y_m, yaw_rad; shape (0,4) when unknown (real robot)
    estimate: np.ndarray              # (N,4) t_s, x_m, y_m, yaw_rad
    speed_mps: np.ndarray             # (N,) speed at each row of `estimate`
    plans: list[tuple[float, np.ndarray]]    # (t_s, (K,2) xy) first plan and each replan
    people: list[np.ndarray]          # per person/track: (M,3) t_s, x_m, y_m
    scans: list[tuple[float, np.ndarray]]    # (t_s, (B,2) endpoints in the map frame), may be empty
    dwa: list[tuple[float, list[np.ndarray]]]  # (t_s, candidate trajectories (K,2)), may be empty
    start: tuple[float, float, float] | None
    goal: tuple[float, float] | None
    title: str                        # scenario/mode/outcome/key figures


def _title(result: dict) -> str:
    reached = result.get("reached")
    outcome = "reached" if reached else "NOT reached"
    why = str(result.get("stack_outcome") or "")
    if not reached and why and why != "reached":
        outcome += f" ({why})"
    parts = [f"{result.get('scenario', '?')} (seed {result.get('seed', '?')}, {result.get('mode', '?')})",
             f"{outcome} in {float(result.get('time_s', 0.0)):.1f} s"]
    figures = [f"path {float(result.get('path_length_m', 0.0)):.2f} m",
               f"collisions {int(result.get('collisions', 0))}",
               f"min clearance {float(result.get('min_clearance_m', 0.0)):.2f} m",
               f"end error {float(result.get('end_error_m', 0.0)):.2f} m"]
    if "loc_rmse_m" in result:
        figures.append(f"loc RMSE {float(result['loc_rmse_m']) * 100:.1f} cm")
    if "navigator" in result and "replans" in result["navigator"]:
        figures.append(f"replans {int(result['navigator']['replans'])}")
    return ": ".join(parts) + "\n" + ", ".join(figures)


def trace_from_mission(mission: Any, result: dict) -> RunTrace:
    """The trace of a finished simulated mission (robotnav.runtime.sim_harness.Mission) and the
    metrics its ``run()`` returned. The grid is the world's own occupancy: the map plus the static
    additions the map does not know (they are part of what the robot drove around)."""
    rec = mission.recorder
    tr = rec.trace()
    t = tr["t"].reshape(-1)
    truth = np.column_stack([t, tr["true_pose"]]) if len(t) else np.zeros((0, 4))
    est = tr["est_pose"]
    has_est = np.isfinite(est).all(axis=1) if len(t) else np.zeros(0, dtype=bool)
    estimate = np.column_stack([t[has_est], est[has_est]]) if has_est.any() else np.zeros((0, 4))
    speed = np.array(rec.speed_mps, dtype=float)[-len(t):] if len(t) else np.zeros(0)
    speed = speed[has_est] if len(speed) == len(t) else np.zeros(len(estimate))
    obs = tr["obstacles"]
    people = [np.column_stack([t, obs[:, i, 0], obs[:, i, 1]]) for i in range(obs.shape[1])] \
        if obs.ndim == 3 and len(obs) == len(t) else []
    frames = rec.frames.frames if rec.frames is not None else []
    sc = mission.scenario
    return RunTrace(grid=mission.world.grid, truth=truth, estimate=estimate, speed_mps=speed,
                    plans=rec.plans.items(), people=people,
                    scans=[(f.t, f.scan_xy) for f in frames], dwa=[(f.t, list(f.dwa)) for f in frames],
                    start=(sc.start.x, sc.start.y, sc.start.yaw), goal=(sc.goal_xy[0], sc.goal_xy[1]),
                    title=_title(result))
