"""Ground-truth metrics of a simulated mission.

Once per control cycle the recorder keeps the true pose, the true states of the moving obstacles
and, when the stack exposes one, its estimated pose (``stack.estimated_pose``), so localisation
and perception can be scored against truth later (``trace()``). Collisions and the minimum
clearance come from the world, which checks them at every physics step.

Memory is bounded: the per-cycle history (``trace()``, the plots, the driven-path shape and the
tracking scores) keeps the last ``capacity`` cycles, and the figures that a long run needs over
its whole length (path length, localisation errors, cycle count) are running statistics. The
harness sizes ``capacity`` to the scenario's time limit, so a scenario's figures cover all of it;
a soak run keeps a window (``history_cycles`` in the result says how many cycles it held).

For the plots it also keeps the plans the stack applied (:class:`PlanHistory`: the first and the
most recent ones, each with the time it was first seen) and the true speed per cycle; for an
animation, when asked (``frames`` > 0), a :class:`FrameBuffer` of what the robot saw and weighed
(scan endpoints, the best DWA candidates) at evenly spaced cycles, never more than ``frames``.
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np

from robotnav.core.types import Pose2D

DRIVEN_PATH_RATE_HZ = 10.0  # rows of ``driven_path`` in the result: enough to recompute its shape


def driven_path_metrics(xy: np.ndarray, distance_field) -> dict:
    """Turning points, total turn and max curvature of a driven path (the planning module's
    trajectory metrics: Douglas-Peucker simplification, then heading changes)."""
    from robotnav.planning.metrics import trajectory_metrics

    if len(xy) < 2:
        return {"turning_points": 0, "total_turn_rad": 0.0, "max_curvature_inv_m": 0.0}
    m = trajectory_metrics(xy, distance_field)
    return {"turning_points": int(m.turning_points), "total_turn_rad": round(float(m.total_turn_rad), 6),
            "max_curvature_inv_m": round(float(m.max_curvature_inv_m), 6)}


class _LocStats:
    """Running localisation errors: the figures of :func:`localization_metrics`, exact over any
    number of cycles in constant memory."""

    def __init__(self) -> None:
        self.n = 0
        self.sum_pos2 = self.sum_yaw2 = self.max_pos = self.last_pos = 0.0

    def add(self, est: tuple[float, float, float], true: tuple[float, float, float]) -> None:
        pos = math.hypot(est[0] - true[0], est[1] - true[1])
        yaw = math.remainder(est[2] - true[2], math.tau)
        self.n += 1
        self.sum_pos2 += pos * pos
        self.sum_yaw2 += yaw * yaw
        self.max_pos = max(self.max_pos, pos)
        self.last_pos = pos

    def figures(self) -> dict:
        return {"loc_rmse_m": math.sqrt(self.sum_pos2 / self.n),
                "loc_yaw_rmse_rad": math.sqrt(self.sum_yaw2 / self.n),
                "loc_final_error_m": self.last_pos, "loc_max_error_m": self.max_pos}


class PlanHistory:
    """The paths the stack applied, as ``(t_s, (K, 2) xy)`` in the order they came: the first one
    and the ``keep - 1`` most recent (``count`` says how many there were). A path is new when the
    stack's ``planned_path`` is another object than at the previous cycle (paths are immutable)."""

    def __init__(self, keep: int = 100) -> None:
        if keep < 2:
            raise ValueError(f"keep must be >= 2, got {keep}")
        self.first: tuple[float, np.ndarray] | None = None
        self.recent: collections.deque[tuple[float, np.ndarray]] = collections.deque(maxlen=keep - 1)
        self.count = 0
        self._last: object | None = None

    def observe(self, t: float, path) -> None:
        if path is None or path is self._last:
            self._last = path
            return
        self._last = path
        xy = np.asarray(path.points, dtype=float).reshape(-1, 2)
        if not len(xy):
            return
        self.count += 1
        if self.first is None:
            self.first = (float(t), xy)
        else:
            self.recent.append((float(t), xy))

    def items(self) -> list[tuple[float, np.ndarray]]:
        return ([self.first] if self.first is not None else []) + list(self.recent)


@dataclasses.dataclass(frozen=True, eq=False)
class Frame:
    """One animation frame's sensor view: scan endpoints in the map frame (B, 2), and the DWA's
    best admissible candidates' trajectories (each (T, 2), the chosen one first; empty when the
    DWA did not run in this or the previous cycle, or found nothing admissible)."""

    t: float
    scan_xy: np.ndarray
    dwa: list[np.ndarray]


class FrameBuffer:
    """Frames at every ``stride``-th cycle, at most ``max_frames``: when full, every other frame
    is dropped and the stride doubles, so a run of any length keeps between half and all of
    ``max_frames``, evenly spaced in time."""

    def __init__(self, max_frames: int, dwa_candidates: int = 16) -> None:
        if max_frames < 2:
            raise ValueError(f"max_frames must be >= 2, got {max_frames}")
        self.max_frames = int(max_frames)
        self.dwa_candidates = int(dwa_candidates)
        self.frames: list[Frame] = []
        self.stride = 1
        self._dwa: object | None = None
        self._dwa_cycle = -10

    def on_cycle(self, cycle: int, t: float, stack) -> None:
        res = getattr(stack, "last_dwa", None)
        if res is not None and res is not self._dwa:
            self._dwa, self._dwa_cycle = res, cycle
        if cycle % self.stride:
            return
        pts = getattr(stack, "scan_points_map", None)
        scan = np.zeros((0, 2)) if pts is None else np.array(pts, dtype=float).reshape(-1, 2)
        fresh = self._dwa is not None and cycle - self._dwa_cycle <= 1
        self.frames.append(Frame(float(t), scan, _best_trajectories(self._dwa, self.dwa_candidates)
                                 if fresh else []))
        if len(self.frames) > self.max_frames:
            self.frames = self.frames[::2]
            self.stride *= 2


def _best_trajectories(res, n: int) -> list[np.ndarray]:
    """The chosen candidate's rollout (x, y) and those of up to ``n - 1`` other admissible ones,
    spread evenly over their ranking (the best's neighbours alone would all look alike): rolled
    out for these only (the DWAResult rolls out all of them on demand)."""
    from robotnav.control.rollout import rollout_xy

    best = int(getattr(res, "best_index", -1))
    if best < 0 or n < 1:
        return []
    total = np.where(res.admissible, res.scores.total, -np.inf)
    ranked = [int(i) for i in np.argsort(-total, kind="stable") if np.isfinite(total[i]) and i != best]
    if len(ranked) > n - 1:
        ranked = [ranked[int(k)] for k in np.unique(np.round(np.linspace(0, len(ranked) - 1, n - 1)))] \
            if n > 1 else []
    idx = np.array([best] + ranked)
    px, py = rollout_xy(res.start.x, res.start.y, res.start.yaw, res.candidates[idx], res.times)
    x0 = np.array([[res.start.x, res.start.y]])
    return [np.vstack([x0, np.column_stack([res.start.x + px[:, k], res.start.y + py[:, k]])])
            for k in range(len(idx))]


class Recorder:
    def __init__(self, world, goal_xy, goal_tolerance_m: float, capacity: int = 1 << 16,
                 frames: int = 0, plans_kept: int = 100) -> None:
        self.world = world
        self.goal = (float(goal_xy[0]), float(goal_xy[1]))
        self.goal_tolerance_m = float(goal_tolerance_m)
        self.stack_outcome: str | None = None  # set by the harness when the stack reports one
        self.capacity = int(capacity)
        keep = self.capacity
        self.t: collections.deque[float] = collections.deque(maxlen=keep)
        self.true_pose: collections.deque[tuple[float, float, float]] = collections.deque(maxlen=keep)
        self.est_pose: collections.deque[tuple[float, float, float] | None] = collections.deque(maxlen=keep)
        self.obstacles: collections.deque[np.ndarray] = collections.deque(maxlen=keep)
        self.tracks: collections.deque[list] = collections.deque(maxlen=keep)  # the stack's moving tracks
        self.truth_moving: collections.deque[np.ndarray] = collections.deque(maxlen=keep)  # visible true movers
        self.speed_mps: collections.deque[float] = collections.deque(maxlen=keep)  # true, over each cycle
        self.plans = PlanHistory(plans_kept)
        self.frames: FrameBuffer | None = FrameBuffer(frames) if frames else None
        self.cycles = 0                    # over the whole run
        self.path_length_m = 0.0
        self._loc = _LocStats()
        self._last_xy: tuple[float, float] | None = None
        obs = list(getattr(world.obstacles, "obstacles", []))
        self._radii = np.array([o.radius_m if o.shape == "circle" else max(o.half_x_m, o.half_y_m)
                                for o in obs])

    def on_cycle(self, t: float, stack) -> None:
        p = self.world.pose
        self.cycles += 1
        step = 0.0
        if self._last_xy is not None:
            step = math.hypot(p.x - self._last_xy[0], p.y - self._last_xy[1])
            self.path_length_m += step
        dt = t - self.t[-1] if self.t else 0.0
        self._last_xy = (p.x, p.y)
        self.t.append(t)
        self.true_pose.append((p.x, p.y, p.yaw))
        self.speed_mps.append(step / dt if dt > 0 else 0.0)  # over the last cycle
        self.plans.observe(t, getattr(stack, "planned_path", None))
        if self.frames is not None:
            self.frames.on_cycle(self.cycles - 1, t, stack)
        est = getattr(stack, "estimated_pose", None)
        e = (est.x, est.y, est.yaw) if isinstance(est, Pose2D) else None
        self.est_pose.append(e)
        if e is not None:
            self._loc.add(e, self.true_pose[-1])
        if len(self.world.obstacles):
            states = self.world.obstacle_states(t)
            self.obstacles.append(states)
        else:
            states = np.zeros((0, 4))
        tracks = getattr(stack, "current_tracks", None)
        if tracks is not None:
            self.tracks.append(list(tracks))
            self.truth_moving.append(self._visible_moving(p, states))

    def _visible_moving(self, p: Pose2D, states: np.ndarray) -> np.ndarray:
        """True obstacles that move and that the lidar can see at least in part (the ray to the
        centre or to either flank reaches it before the static world does)."""
        if not len(states):
            return np.zeros((0, 5))
        moving = np.hypot(states[:, 2], states[:, 3]) > 0.05
        dx, dy = states[:, 0] - p.x, states[:, 1] - p.y
        dist = np.hypot(dx, dy)
        bearing = np.arctan2(dy, dx)
        radii = self._radii
        # np.clip(q, 0, 1) as two comparisons: the same values without np.clip's ~5 µs of overhead
        half = 0.8 * np.arcsin(np.minimum(np.maximum(radii / np.maximum(dist, 1e-9), 0.0), 1.0))
        # the three rays of every obstacle in one cast (each beam is cast on its own)
        rays = np.concatenate([bearing + k * half for k in (-1.0, 0.0, 1.0)])
        wall = self.world.caster.cast(np.array([p.x, p.y]), rays, 12.0).reshape(3, -1)
        reach = dist - radii
        keep = moving & ((wall[0] > reach) | (wall[1] > reach) | (wall[2] > reach))
        out = np.empty((int(keep.sum()), 5))
        out[:, :4] = states[keep]
        out[:, 4] = radii[keep]
        return out

    def perception_figures(self) -> dict:
        """Tracking scored against truth: only when the stack reports tracks."""
        if not self.tracks:
            return {}
        from robotnav.perception.scoring import score_tracks

        xy = np.array(self.true_pose).reshape(-1, 3)[:, :2]
        dt = float(np.median(np.diff(self.t))) if len(self.t) > 1 else 0.05
        out = score_tracks(list(self.tracks), list(self.truth_moving), robot_xy_per_cycle=xy, dt_s=dt,
                           speed_range_mps=(0.3, 1.2))
        return {k: (None if v is None else round(float(v), 6)) for k, v in out.items()}

    def localization_figures(self) -> dict:
        """Over the whole run (running statistics)."""
        if not self._loc.n:
            return {}
        return {k: round(v, 6) for k, v in self._loc.figures().items()}

    def trace(self) -> dict:
        """Per-cycle arrays: t (K,), true_pose (K, 3), est_pose (K, 3; NaN when absent),
        obstacles (K, M, 4: x, y, vx, vy)."""
        est = np.array([e if e is not None else (np.nan,) * 3 for e in self.est_pose]).reshape(-1, 3)
        obs = np.array(self.obstacles) if self.obstacles else np.zeros((len(self.t), 0, 4))
        return {"t": np.array(self.t), "true_pose": np.array(self.true_pose).reshape(-1, 3),
                "est_pose": est, "obstacles": obs}

    def driven_xy(self) -> np.ndarray:
        return np.array(self.true_pose).reshape(-1, 3)[:, :2]

    def driven_path(self, rate_hz: float = DRIVEN_PATH_RATE_HZ) -> list[list[float]]:
        """The true path as ``[t_s, x_m, y_m, yaw_rad]`` rows at ``rate_hz`` (the kept window):
        the first cycle at or after each multiple of ``1 / rate_hz`` from the first recorded one
        (every cycle when the loop runs slower than that). JSON-ready, rounded to 0.1 mm / 1 µrad."""
        if not self.t:
            return []
        t = np.array(self.t)
        pose = np.array(self.true_pose).reshape(-1, 3)
        tick = np.floor((t - t[0]) * rate_hz + 1e-6)
        keep = np.ones(len(t), dtype=bool)
        keep[1:] = tick[1:] != tick[:-1]
        rows = np.column_stack([t[keep].round(6), pose[keep, :2].round(4), pose[keep, 2].round(6)])
        return rows.tolist()

    def result(self) -> dict:
        path = self.driven_path()
        # the shape figures from the very rows the result publishes, so anyone recomputes them
        xy = np.array(path)[:, 1:3] if path else np.zeros((0, 2))
        end = self.world.pose
        end_err = math.hypot(end.x - self.goal[0], end.y - self.goal[1])
        world = self.world
        est = [e for e in self.est_pose if e is not None]
        outcome = self.stack_outcome
        reached = end_err <= self.goal_tolerance_m and (outcome is None or outcome == "reached")
        out = {
            "reached": bool(reached),
            "time_s": round(self.t[-1] if self.t else world.t, 6),
            "path_length_m": round(self.path_length_m, 6),
            **driven_path_metrics(xy, world.static_map.distance),
            "collisions": len(world.collisions),
            "collision_events": [c.as_dict() for c in world.collisions],
            "min_clearance_m": round(float(world.min_clearance_m), 6),
            "end_error_m": round(end_err, 6),
            "goal_tolerance_m": self.goal_tolerance_m,
            "end_pose": [round(end.x, 6), round(end.y, 6), round(end.yaw, 6)],
            "driven_path": path,
        }
        if self.cycles > len(self.t):  # shape and tracking figures cover the kept window only
            out["history_cycles"] = len(self.t)
        if est:
            e = self.est_pose[-1] or est[-1]
            out["end_estimate_error_m"] = round(math.hypot(e[0] - end.x, e[1] - end.y), 6)
        out.update(self.localization_figures())
        out.update(self.perception_figures())
        return out
