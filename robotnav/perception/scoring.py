"""Scoring tracks against ground truth (the simulator knows where the obstacles really are).

Pure function of what perception reported and what was true, cycle by cycle; no simulator import.
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Sequence

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment


def score_tracks(tracks_per_cycle: Sequence[Sequence], truth_per_cycle: Sequence[npt.ArrayLike],
                 *, robot_xy_per_cycle: np.ndarray | Sequence | None = None, dt_s: float = 0.1,
                 gate_m: float = 0.5, near_m: float = 4.0,
                 speed_range_mps: tuple[float, float] | None = None,
                 settle_s: float = 0.5, maneuver_mps: float = 0.3) -> dict:
    """Track figures over a run.

    ``tracks_per_cycle[k]``: the tracks reported at cycle ``k`` (objects with ``id``, ``position``,
    ``velocity`` and optionally ``confirmed``; unconfirmed ones are ignored), normally
    ``Perception.moving_tracks(t)``. ``truth_per_cycle[k]``: the true moving obstacles at the same
    time, as ``(x, y, vx, vy, radius)``. Each cycle, tracks and obstacles are paired by the
    assignment minimising total distance, pairs farther apart than ``gate_m`` dropped.

    * ``track_pos_rmse_m`` / ``track_vel_rmse_mps``: over matched pairs (velocity only for
      obstacles whose speed is inside ``speed_range_mps``, if given); ``None`` without pairs.
    * ``missed_obstacle_s``: cycles x ``dt_s`` in which an obstacle within ``near_m`` of the robot
      (``robot_xy_per_cycle[k]``; every obstacle if not given) had no matched track.
    * ``false_tracks``: track ids unmatched in at least half the cycles they were reported in.
    * ``track_vel_rmse_steady_mps``: ``track_vel_rmse_mps`` without the samples taken less than
      ``settle_s`` after the obstacle's true velocity jumped (by more than ``maneuver_mps`` from one
      cycle to the next: the scenarios' walkers turn round at once), and
      ``vel_samples_after_maneuver``, how many those were. No estimator can know a velocity
      change before it has seen a few scans of it (the velocity of ``n`` positions ``dt`` apart
      with noise ``s`` is known to about ``s sqrt(12 / n^3) / dt``), so the first is what the
      tracker does between turns; the headline figure keeps every sample. Obstacles are followed
      from cycle to cycle by position (the nearest true obstacle of the previous cycle within
      ``gate_m``).
    """
    if len(tracks_per_cycle) != len(truth_per_cycle):
        raise ValueError(f"{len(tracks_per_cycle)} cycles of tracks but {len(truth_per_cycle)} of truth")
    if robot_xy_per_cycle is not None and len(robot_xy_per_cycle) != len(truth_per_cycle):
        raise ValueError("robot_xy_per_cycle must have one position per cycle")
    pos_sq: list[float] = []
    vel_sq: list[float] = []
    steady_sq: list[float] = []
    recent: list[tuple[np.ndarray, np.ndarray]] = []   # (truth, change) of the last cycles
    missed_cycles = 0
    reported: dict = defaultdict(int)
    matched_n: dict = defaultdict(int)
    for k, (tracks_k, truth_k) in enumerate(zip(tracks_per_cycle, truth_per_cycle, strict=True)):
        tracks = [t for t in tracks_k if getattr(t, "confirmed", True)]
        truth = np.asarray(truth_k, dtype=float).reshape(-1, 5)
        change = _last_change(truth, recent, k * dt_s, gate_m, maneuver_mps)
        recent = (recent + [(truth, change)])[-max(1, math.ceil(settle_s / dt_s)):]
        for t in tracks:
            reported[t.id] += 1
        matched = np.zeros(len(truth), dtype=bool)
        if tracks and len(truth):
            tp = np.array([t.position for t in tracks], dtype=float)
            tv = np.array([t.velocity for t in tracks], dtype=float)
            dist = np.hypot(tp[:, None, 0] - truth[None, :, 0], tp[:, None, 1] - truth[None, :, 1])
            rows, cols = linear_sum_assignment(dist)
            for r, c in zip(rows, cols, strict=True):
                if dist[r, c] > gate_m:
                    continue
                matched[c] = True
                matched_n[tracks[r].id] += 1
                pos_sq.append(dist[r, c] ** 2)
                speed = math.hypot(truth[c, 2], truth[c, 3])
                if speed_range_mps is None or speed_range_mps[0] <= speed <= speed_range_mps[1]:
                    e2 = float(np.sum((tv[r] - truth[c, 2:4]) ** 2))
                    vel_sq.append(e2)
                    if k * dt_s - change[c] >= settle_s - 1e-9:
                        steady_sq.append(e2)
        if len(truth):
            if robot_xy_per_cycle is None:
                near = np.ones(len(truth), dtype=bool)
            else:
                rx, ry = np.asarray(robot_xy_per_cycle[k], dtype=float)[:2]
                near = np.hypot(truth[:, 0] - rx, truth[:, 1] - ry) <= near_m
            if np.any(near & ~matched):
                missed_cycles += 1
    false = sum(1 for tid, n in reported.items() if matched_n.get(tid, 0) * 2 < n + 1)
    return {
        "track_pos_rmse_m": math.sqrt(sum(pos_sq) / len(pos_sq)) if pos_sq else None,
        "track_vel_rmse_mps": math.sqrt(sum(vel_sq) / len(vel_sq)) if vel_sq else None,
        "track_vel_rmse_steady_mps": (math.sqrt(sum(steady_sq) / len(steady_sq))
                                      if steady_sq else None),
        "vel_samples_after_maneuver": len(vel_sq) - len(steady_sq),
        "missed_obstacle_s": missed_cycles * dt_s,
        "false_tracks": false,
        "matched_samples": len(pos_sq),
    }


def _last_change(truth: np.ndarray, recent: list, t: float, gate_m: float,
                 jump_mps: float) -> np.ndarray:
    """Per true obstacle: when its velocity last jumped (-inf: not seen to). Each is linked to the
    nearest obstacle within ``gate_m`` of the latest of the ``recent`` cycles that has one (an
    obstacle drops out of the moving truth for a cycle as it stands still to turn round)."""
    out = np.full(len(truth), -math.inf)
    todo = np.ones(len(truth), dtype=bool)
    for prev, prev_change in reversed(recent):
        if not todo.any():
            break
        if not len(prev):
            continue
        d = np.hypot(truth[:, None, 0] - prev[None, :, 0], truth[:, None, 1] - prev[None, :, 1])
        j = np.argmin(d, axis=1)
        linked = todo & (d[np.arange(len(truth)), j] <= gate_m)
        jumped = np.hypot(*(truth[:, 2:4] - prev[j, 2:4]).T) > jump_mps
        out[linked] = np.where(jumped[linked], t, prev_change[j[linked]])
        todo &= ~linked
    return out
