"""The four evaluation terms of paper eq. 13, each "higher is better" and never negative.

head  pi minus an angular deviation (rad) from the direction to the local goal. A differential
      base (the paper): its heading at the rollout's end against the bearing from the end point to
      the goal. A holonomic base: its direction of travel, taken as the rollout's chord (start to
      end point), against the bearing from the start to the goal. (The end point's bearing is
      unstable once the goal is within one rollout length: rollouts curl to point their tip at
      it. The chord is not.) A rollout that does not translate has no direction of travel and
      deviates pi/2 (neutral). A differential rollout ending within ``goal_radius_m`` of the goal
      deviates 0; a holonomic base already that close deviates 0 if it stays, pi/2 if not. Then a
      share ``yaw_weight`` of the holonomic deviation is its end heading's deviation from a target
      heading: by default (``yaw_mode: hold``) the current heading, so the base rotates only when
      that buys something, and never uses rotation as a free knob to fine-tune where its rollouts
      end or twirls on arrival (Nav2's twirling critic); with ``face_goal`` the bearing to the
      goal (within ``face_goal_min_dist_m`` of it: the current heading again).
stob  the smallest clearance (m) from static obstacles (map field and scan) along the rollout
      and along its path stretched to the fastest candidate's length (same turn), beyond the
      footprint, capped at ``stob_cap_m``. (On the time-based rollout alone a slow candidate
      never gets near anything, so stob would reward slowness and the robot crawl.)
dyob  the smallest gap (m) between the footprint and any dynamic obstacle's disc, the obstacle
      predicted at its velocity to the same time step, capped at ``dyob_cap_m``.
velo  progress speed (m/s): how much nearer the goal the rollout ends, per second of horizon,
      floored at 0 (so overshooting a close goal earns nothing and the robot does not orbit it).
smooth (not in the paper; weight ``epsilon_smooth``, 0 by default) pi minus the change (rad) of
      the direction of travel (the rollout's chord, map frame) from the previous command's. Speed
      changes cost nothing (the robot may brake or accelerate freely); a candidate that does not
      translate, or no previous moving command, is neutral (pi/2). It keeps the robot on the course
      it chose instead of re-deciding each cycle between near-equal candidates, whose flicker
      shows as small lateral wiggles (turning points) of the driven path.

``normalise`` divides a term by its sum over the admissible candidates (eqs. 14-17).
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.control.workspace import Workspace, scratch
from robotnav.core.types import wrap_angle


def head(start_xy, start_yaw: float, end_x, end_y, end_yaw, goal_xy, *, holonomic: bool,
         yaw_weight: float, goal_radius_m: float, face_goal: bool = False,
         face_goal_min_dist_m: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """``(score, deviation_rad)`` per candidate from the rollouts' end states (map frame)."""
    ends_at_goal = np.hypot(goal_xy[0] - end_x, goal_xy[1] - end_y) <= goal_radius_m
    if holonomic:
        cx, cy = end_x - start_xy[0], end_y - start_xy[1]
        moving = np.hypot(cx, cy) > 1e-6
        travel = np.arctan2(cy, cx)  # the rollout's chord: where it goes over the horizon
        bearing = math.atan2(goal_xy[1] - start_xy[1], goal_xy[0] - start_xy[0])
        if math.hypot(goal_xy[0] - start_xy[0], goal_xy[1] - start_xy[1]) <= goal_radius_m:
            dev = np.where(ends_at_goal, 0.0, 0.5 * math.pi)  # arrived: stay
        else:
            dev = np.where(moving, np.abs(wrap_angle(bearing - travel)), 0.5 * math.pi)
        if yaw_weight > 0:
            far = math.hypot(goal_xy[0] - start_xy[0], goal_xy[1] - start_xy[1]) > face_goal_min_dist_m
            target = bearing if (face_goal and far) else start_yaw
            dev = (1.0 - yaw_weight) * dev + yaw_weight * np.abs(wrap_angle(target - end_yaw))
    else:
        bearing = np.arctan2(goal_xy[1] - end_y, goal_xy[0] - end_x)
        dev = np.where(ends_at_goal, 0.0, np.abs(wrap_angle(bearing - end_yaw)))
    return math.pi - dev, dev


def stob(min_clearance_m: np.ndarray, footprint_radius_m: float, cap_m: float) -> np.ndarray:
    return np.clip(min_clearance_m - footprint_radius_m, 0.0, cap_m)


def dynamic_gap(px: np.ndarray, py: np.ndarray, times: np.ndarray, obstacles: np.ndarray,
                footprint_radius_m: float, work: Workspace | None = None) -> np.ndarray:
    """Smallest gap (m) between footprint and obstacle discs over time, per candidate.

    ``px, py`` (T, K) rollout positions at ``times`` (T,); ``obstacles`` (M, 5): x, y, vx, vy,
    radius, positions in the rollouts' coordinates, each predicted to ``x + vx t``. Negative
    means the discs overlap. One (T, M, K) array of squared distances, reduced over time first
    (the radius does not depend on time), so the square root is taken only M x K times.
    """
    buf = scratch(work)
    dt = px.dtype
    shape = (px.shape[0], obstacles.shape[0], px.shape[1])
    ob = obstacles.astype(dt)
    t = np.asarray(times, dtype=dt)[:, None]
    ox = (ob[:, 0][None, :] + ob[:, 2][None, :] * t)[:, :, None]   # (T, M, 1) predicted centres
    oy = (ob[:, 1][None, :] + ob[:, 3][None, :] * t)[:, :, None]
    dx = np.subtract(px[:, None, :], ox, out=buf("dyn_dx", shape, dt))
    dy = np.subtract(py[:, None, :], oy, out=buf("dyn_dy", shape, dt))
    dx *= dx
    dy *= dy
    dx += dy
    d = np.sqrt(dx.min(axis=0)) - ob[:, 4][:, None]  # (M, K)
    return d.min(axis=0) - footprint_radius_m


def first_contact_s(px: np.ndarray, py: np.ndarray, times: np.ndarray, obstacles: np.ndarray,
                    footprint_radius_m: float) -> np.ndarray:
    """Time (s) of each candidate's first overlap with any obstacle disc, ``inf`` if none.

    Same inputs and prediction as :func:`dynamic_gap`; one (T, M, K) comparison of squared
    distances with the squared contact distances.
    """
    dt = px.dtype
    ob = obstacles.astype(dt)
    t = np.asarray(times, dtype=dt)[:, None]
    ox = (ob[:, 0][None, :] + ob[:, 2][None, :] * t)[:, :, None]
    oy = (ob[:, 1][None, :] + ob[:, 3][None, :] * t)[:, :, None]
    reach2 = ((ob[:, 4] + dt.type(footprint_radius_m)) ** 2)[None, :, None]
    hit = ((px[:, None, :] - ox) ** 2 + (py[:, None, :] - oy) ** 2 <= reach2).any(axis=1)  # (T, K)
    first = hit.argmax(axis=0)
    return np.where(hit.any(axis=0), np.asarray(times, dtype=float)[first], math.inf)


def velo(start_xy, end_x, end_y, goal_xy, horizon_s: float) -> np.ndarray:
    d0 = math.hypot(goal_xy[0] - start_xy[0], goal_xy[1] - start_xy[1])
    d1 = np.hypot(goal_xy[0] - end_x, goal_xy[1] - end_y)
    return np.maximum(d0 - d1, 0.0) / horizon_s


def smooth(chord_x: np.ndarray, chord_y: np.ndarray, previous_dir_rad: float | None) -> np.ndarray:
    """The smooth term per candidate from the rollouts' chords (end minus start, map frame) and
    the previous command's direction of travel (None: it did not translate)."""
    moving = np.hypot(chord_x, chord_y) > 1e-6
    if previous_dir_rad is None:
        return np.full(len(chord_x), 0.5 * math.pi)
    dev = np.abs(wrap_angle(np.arctan2(chord_y, chord_x) - previous_dir_rad))
    return math.pi - np.where(moving, dev, 0.5 * math.pi)


def normalise(term: np.ndarray, admissible: np.ndarray) -> np.ndarray:
    """``term / sum(term over admissible)``; 0 where not admissible or when the sum is 0."""
    t = np.where(admissible, term, 0.0)
    s = float(t.sum())
    return t / s if s > 0 else np.zeros_like(t)
