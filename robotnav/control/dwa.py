"""The improved Dynamic Window Approach (paper section IV), vectorised over all candidates.

One call of :meth:`DWAController.compute` is one control cycle:

1. **Velocity space.** Per axis, the limits (eq. 10) intersected with what the acceleration
   limits reach within one control period from the current velocity (eq. 11). A mecanum base
   samples a 3-D grid over (vx, vy, wz); a differential base a 2-D grid over (v, wz). Each axis
   gets ``samples_*`` evenly spaced values across its window, so the window always contains
   motion, also from standstill. Candidates whose wheel speeds exceed ``max_wheel_speed_radps``
   or whose translational speed exceeds the navigator's ``speed_limit_mps`` are dropped. When the
   current velocity lies outside the limits, that axis brakes at its full deceleration (never a
   jump beyond the acceleration limits).
2. **Rollout.** Every candidate is held for ``sim_time_s`` and sampled every ``sim_dt_s``
   (eq. 6 integrated exactly, see :mod:`robotnav.control.rollout`): one array expression over
   (T steps, K candidates), no loop over candidates or time. For stob each candidate also gets a
   *path* of the fastest candidate's length with the same turn (its translation scaled up), a
   quarter as many samples: on the time-based rollout alone a slow candidate never gets near
   anything, so stob would reward slowness and the robot would crawl towards whatever is ahead.
3. **Obstacles.** Static clearance at every rollout point from one window that merges the static
   clearance field with the scan endpoints (:mod:`robotnav.control.clearance`); dynamic obstacles
   (x, y, vx, vy, radius) are predicted at constant velocity to the same time steps and compared
   with the rollout at each step as one (T, M, K) array.
4. **Rejection.** A candidate is discarded when its footprint (a disc of
   ``footprint_radius_m``) touches a static obstacle or a predicted dynamic obstacle within the
   horizon, or when it violates eq. 12: the robot must be able to stop within the free distance
   ``dist`` along the trajectory. Braking along its own path (all components decelerated in
   proportion, so the path does not change), it needs ``T_stop = max(|vx|/ax, |vy|/ay, |wz|/alpha)``
   and covers ``s = |v| * control_period + |v| * T_stop / 2`` (one period of reaction). ``dist`` is
   the length travelled before the first point whose clearance is at most the footprint radius, or,
   for a rollout free over the whole horizon, its length plus its end clearance beyond the
   footprint (free space known to be there). With a long horizon the collision test is the binding
   one; eq. 12 matters when ``sim_time_s`` is shorter than the braking manoeuvre. When the robot
   already overlaps an obstacle (clearance at its pose <= footprint radius), a candidate counts as
   colliding only where it goes deeper than it is now, so the robot can back out.
   When no candidate remains the command is a stop (zero twist), ``ok`` is False and ``reason`` is
   ``"no admissible trajectory"`` -- unless only moving obstacles rule the candidates out: a
   stopped robot is run into just the same, so it then evades, taking among the candidates that
   are statically safe and pass eq. 12 the one with the largest (least negative) dynamic gap, ties
   broken by the latest first contact (``ok`` True, ``reason`` :data:`EVADING`,
   ``stats["evading"]``).
5. **Evaluation (eqs. 13-17).** ``G = sigma * (alpha*head/sum(head) + beta*stob/sum(stob) +
   delta*dyob/sum(dyob) + gamma*velo/sum(velo))`` over the admissible candidates. **Sign
   convention: every term is "higher is better" and the controller maximises G.** head = pi minus
   the heading deviation, stob / dyob = clearances, velo = progress speed (see
   :mod:`robotnav.control.critics`). So a larger alpha prefers better goal alignment, a larger
   beta more clearance, a larger delta more room from moving obstacles, a larger gamma faster
   progress.

A term not in the paper, off by default (``epsilon_smooth``): ``+ sigma*epsilon*smooth/sum(smooth)``,
how little a candidate changes the direction of travel of the previous command
(:func:`robotnav.control.critics.smooth`): it keeps the robot on the course it chose rather than
re-deciding between near-equal candidates each cycle; speed changes cost nothing.

Yaw of a holonomic base: head measures the direction of travel (the rollout's chord), not the
heading, so the base strafes when that is the shortest way. A share ``yaw_weight`` (0.3) of head
asks the end heading to stay where it is (``yaw_mode: hold``, the default): the RPLidar sees all
round, so turning to face the direction of travel buys little, and without this the heading is a
free variable the optimiser uses to bend rollouts, which shows as twirling and arcs.
``yaw_mode: face_goal`` turns the base towards the goal instead (mecanum rollers slip more
sideways, so long runs are cheaper facing forward), holding the heading in the last
``face_goal_min_dist_m``. The navigator aligns the final goal yaw itself.

Inputs are in the map frame. ``scan_points_xy`` are the valid scan endpoints (perception's
``points_map``, or :func:`scan_points_map` here); rows that are not finite are dropped and counted
in ``result.stats``. An empty scan or None is valid (no scan obstacles).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from functools import cached_property
from typing import Any

import numpy as np

from robotnav.control import critics
from robotnav.control.clearance import build_window
from robotnav.control.params import DWAParams
from robotnav.control.rollout import rollout_xy
from robotnav.control.workspace import Workspace
from robotnav.core.types import LaserScan, Pose2D, Twist2D, wrap_angle
from robotnav.maps.grid import DistanceField

NO_ADMISSIBLE = "no admissible trajectory"
_NO_FIELD = np.zeros((1, 1))
_NO_POINTS = np.zeros((0, 2))
EVADING = "ok (evading a moving obstacle: no collision-free trajectory)"


def scan_points_map(scan: LaserScan, pose: Pose2D) -> np.ndarray:
    """Valid beam endpoints of ``scan`` (NaN, inf, 0 and out-of-range beams dropped) in the map
    frame, for a robot at ``pose`` (no de-skew: perception does that)."""
    return pose.transform_points(scan.points_base())


@dataclasses.dataclass(frozen=True, eq=False)
class DWAScores:
    """Per candidate (K,), the weighted, normalised terms of eq. 13 (sigma*alpha*normal_head, ...)
    and their ``total``; rejected candidates score 0 in each term and ``-inf`` in total."""

    head: np.ndarray
    stob: np.ndarray
    dyob: np.ndarray
    velo: np.ndarray
    total: np.ndarray


@dataclasses.dataclass(frozen=True, eq=False)
class DWATerms:
    """Per candidate (K,), the raw values behind the scores."""

    head_dev_rad: np.ndarray
    stob_m: np.ndarray
    dyob_m: np.ndarray
    velo_mps: np.ndarray
    clearance_m: np.ndarray
    free_dist_m: np.ndarray
    brake_dist_m: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


@dataclasses.dataclass(frozen=True, eq=False)
class DWAResult:
    """One cycle's decision and, for debugging and plots, every candidate's rollout and scores.

    ``scores`` (:class:`DWAScores`) holds the weighted, normalised terms and their total;
    ``terms`` (:class:`DWATerms`) the raw values.
    """

    twist: Twist2D
    ok: bool
    reason: str
    candidates: np.ndarray              # (K, 3) vx, vy, wz
    scores: DWAScores
    terms: DWATerms
    admissible: np.ndarray              # (K,) bool
    best_index: int                     # -1 when none is admissible
    stats: dict
    start: Pose2D
    times: np.ndarray                   # (T,) s after now

    @cached_property
    def trajectories(self) -> np.ndarray:
        """(K, T, 3) map-frame x, y, yaw (wrapped) of every candidate at ``times``.

        Computed on first access (in float64, the same closed form the controller used), so a
        cycle whose rollouts nobody plots does not pay for them.
        """
        k, t = len(self.candidates), len(self.times)
        if k == 0:
            return np.zeros((0, t, 3))
        px, py = rollout_xy(self.start.x, self.start.y, self.start.yaw, self.candidates, self.times)
        yaw = wrap_angle(self.start.yaw + self.candidates[:, 2:3] * self.times[None, :])
        return np.stack([self.start.x + px.T, self.start.y + py.T, yaw], axis=-1)

    @property
    def best_trajectory(self) -> np.ndarray | None:
        return None if self.best_index < 0 else self.trajectories[self.best_index]


class DWAController:
    """The local controller. See the module docstring for the algorithm and its conventions."""

    def __init__(self, params: DWAParams, limits, kinematics, footprint_radius_m: float,
                 control_period_s: float, fused: bool = True) -> None:
        if not footprint_radius_m > 0:
            raise ValueError(f"footprint_radius_m must be > 0, got {footprint_radius_m}")
        if not control_period_s > 0:
            raise ValueError(f"control_period_s must be > 0, got {control_period_s}")
        self.params = params
        self.limits = limits
        self.kinematics = kinematics
        self.holonomic = bool(getattr(kinematics, "holonomic", False))
        self.footprint_radius_m = float(footprint_radius_m)
        self.control_period_s = float(control_period_s)
        n = params.n_steps
        self.times = params.sim_dt_s * np.arange(1, n + 1, dtype=float)
        self.times.setflags(write=False)
        self._times32 = self.times.astype(np.float32)
        self._dtype = np.float32
        self._work = Workspace()  # scratch arrays reused every cycle (one controller, one thread)
        self._work_stob = Workspace()
        n_stob = max(2, -(-n // 4))  # a quarter of the steps: a score, not the collision test
        self._stob_times32 = (self.times[-1] * np.arange(1, n_stob + 1) / n_stob).astype(np.float32)
        self._t_prev = np.concatenate([[0.0], self.times])
        # the compiled kernels of robotnav.control.fused (False: the numpy reference, same choices)
        self.fused = bool(fused)
        self._constants = self._kernel_constants()
        self._cs_buf = np.empty(2)
        self._vel_buf = np.empty(3)
        from robotnav.control.fused import N_STATE

        self._state = np.empty(N_STATE)  # fused.cycle's pose, goal, scalars and field geometry
        # the direction of travel (map frame) of the last command: the smooth term's reference;
        # None after a stop or a command that did not translate
        self._previous: float | None = None

    def _kernel_constants(self) -> np.ndarray:
        """This controller's numbers, as :func:`robotnav.control.fused.cycle` reads them."""
        from robotnav.control import fused as F

        p, lim = self.params, self.limits
        c = np.zeros(F.N_CONSTANTS)
        c[[F.C_AX, F.C_AY, F.C_ALPHA, F.C_MAX_WHEEL]] = (lim.max_ax_mps2, lim.max_ay_mps2, lim.max_alpha_radps2,
                                                         lim.max_wheel_speed_radps)
        c[[F.C_R_FP, F.C_STOB_CAP, F.C_DYOB_CAP, F.C_LOCAL_RES]] = (self.footprint_radius_m, p.stob_cap_m,
                                                                    p.dyob_cap_m, p.local_resolution_m)
        c[[F.C_PERIOD, F.C_HORIZON, F.C_YAW_WEIGHT, F.C_GOAL_RADIUS]] = (self.control_period_s, float(self.times[-1]),
                                                                         p.yaw_weight, p.goal_radius_m)
        w = p.sigma
        c[[F.C_W_HEAD, F.C_W_STOB, F.C_W_DYOB, F.C_W_VELO, F.C_W_SMOOTH]] = (
            w * p.alpha_head, w * p.beta_stob, w * p.delta_dyob, w * p.gamma_velo, w * p.epsilon_smooth)
        c[[F.C_VX_LO, F.C_VX_HI, F.C_VY_LO, F.C_VY_HI, F.C_WZ_LO, F.C_WZ_HI]] = (
            lim.min_vx_mps, lim.max_vx_mps, -lim.max_vy_mps, lim.max_vy_mps, -lim.max_wz_radps, lim.max_wz_radps)
        c[[F.C_NVX, F.C_NVY, F.C_NWZ]] = (p.samples_vx, p.samples_vy, p.samples_wz)
        c[F.C_MAX_ACC_XY] = min(lim.max_ax_mps2, lim.max_ay_mps2)
        if self.holonomic:
            # the wheel speeds of unit twists: the inverse kinematics as a (4, 3) matrix
            self._kin = np.ascontiguousarray(self.kinematics.inverse_array(np.eye(3)).T, dtype=float)
        else:
            self._kin = np.array([[self.kinematics.wheel_radius_m, self.kinematics.ly_m, 0.0]])
        return c

    # -- velocity space (eqs. 10, 11) -------------------------------------------------------
    def candidates(self, velocity: Twist2D, speed_limit_mps: float | None = None) -> np.ndarray:
        """The sampled dynamic window: (K, 3) body twists reachable within one control period."""
        p, lim, dt = self.params, self.limits, self.control_period_s
        vx = _axis(velocity.vx, lim.max_ax_mps2 * dt, lim.min_vx_mps, lim.max_vx_mps, p.samples_vx)
        wz = _axis(velocity.wz, lim.max_alpha_radps2 * dt, -lim.max_wz_radps, lim.max_wz_radps, p.samples_wz)
        if self.holonomic:
            vy = _axis(velocity.vy, lim.max_ay_mps2 * dt, -lim.max_vy_mps, lim.max_vy_mps, p.samples_vy)
        else:
            vy = np.zeros(1)
        g: np.ndarray = np.empty((len(vx), len(vy), len(wz), 3))
        g[..., 0] = vx[:, None, None]
        g[..., 1] = vy[None, :, None]
        g[..., 2] = wz[None, None, :]
        g = g.reshape(-1, 3)
        w = np.abs(self.kinematics.inverse_array(g))
        wheels = np.maximum(np.maximum(w[:, 0], w[:, 1]), np.maximum(w[:, 2], w[:, 3]))
        keep = wheels <= lim.max_wheel_speed_radps * (1 + 1e-9)
        if speed_limit_mps is not None and math.isfinite(speed_limit_mps):
            speed = np.hypot(g[:, 0], g[:, 1])
            cur = math.hypot(velocity.vx, velocity.vy)
            # above the limit already: allow braking towards it at the acceleration limit
            allowed = max(float(speed_limit_mps), cur - min(lim.max_ax_mps2, lim.max_ay_mps2) * dt, 0.0)
            keep &= speed <= allowed + 1e-9
        if not keep.any():  # nothing within the wheel/speed limits: brake as hard as allowed
            keep = wheels <= wheels.min() + 1e-9
        return g[keep]

    # -- one control cycle ------------------------------------------------------------------
    def compute(self, pose: Pose2D, velocity: Twist2D, local_goal_xy, *,
                static_field: DistanceField | None = None, scan_points_xy: np.ndarray | None = None,
                dynamic_obstacles=(), speed_limit_mps: float | None = None) -> DWAResult:
        """One control cycle. All positions in the map frame.

        ``static_field``: clearance field of the static map or costmap; ``scan_points_xy``: (N, 2)
        latest valid scan endpoints; ``dynamic_obstacles``: (x, y, vx, vy, radius) rows or tracks
        with ``position``, ``velocity`` and ``radius``; ``speed_limit_mps``: cap on translational
        speed (the navigator's final approach). Non-finite points and obstacles are dropped and
        counted in ``stats``; a non-finite pose, velocity or goal gives a stop with ``ok`` False.
        Arrays of the wrong shape are a programming error (ValueError).
        """
        p, r_fp = self.params, self.footprint_radius_m
        stats: dict[str, Any] = {"dropped_points": 0, "dropped_obstacles": 0}
        goal = np.asarray(local_goal_xy, dtype=float).reshape(-1)
        if goal.shape != (2,) or not all(map(math.isfinite, goal.tolist())) or not _finite_pose(pose, velocity):
            return self._stop("invalid input: pose, velocity and local goal must be finite", stats, pose)
        points = _clean_points(scan_points_xy, stats)
        obstacles = _clean_obstacles(dynamic_obstacles, stats)
        if self.fused and (static_field is None or static_field.origin.yaw == 0.0):
            return self._compute_fused(pose, velocity, goal, static_field, points, obstacles, speed_limit_mps, stats)

        v = self.candidates(velocity, speed_limit_mps)
        k, horizon, dt32 = len(v), float(self.times[-1]), self._dtype
        speed = np.hypot(v[:, 0], v[:, 1])
        # stob's paths: every candidate's translation scaled to the fastest one's speed, its turn
        # kept, so paths of one length are compared; the time-based rollout alone would make
        # slowness look safe and the robot crawl towards anything ahead of it
        s_ref = float(speed.max())
        scale = np.ones(k)
        moving = speed > 1e-9
        scale[moving] = s_ref / speed[moving]
        px, py = rollout_xy(pose.x, pose.y, pose.yaw, v, self._times32, dtype=dt32, work=self._work)
        vs = v * np.column_stack([scale, scale, np.ones(k)])
        sx, sy = rollout_xy(pose.x, pose.y, pose.yaw, vs, self._stob_times32, dtype=dt32, work=self._work_stob)
        lo_x, lo_y = min(float(px.min()), float(sx.min())), min(float(py.min()), float(sy.min()))
        hi_x, hi_y = max(float(px.max()), float(sx.max())), max(float(py.max()), float(sy.max()))
        reach = s_ref * horizon

        # static clearance along every rollout (and at the start pose), exact up to `margin`
        margin = p.stob_cap_m + r_fp + 2 * p.local_resolution_m
        bounds = (pose.x + min(lo_x, 0.0) - margin, pose.y + min(lo_y, 0.0) - margin,
                  pose.x + max(hi_x, 0.0) + margin, pose.y + max(hi_y, 0.0) + margin)
        window = build_window(bounds, static_field, points, p.local_resolution_m)
        if window is None:
            c_start = math.inf
            min_clear = np.full(k, math.inf)
            static_hit: np.ndarray = np.zeros(k, bool)
            free_dist = np.full(k, math.inf)
        else:
            window = window.relative_to(pose.x, pose.y)  # rollouts are relative to the pose
            c_start = window.at_point(0.0, 0.0)
            # overlapping an obstacle already: only going deeper counts as a collision
            threshold = min(r_fp, c_start) if c_start <= r_fp else r_fp
            clear = window.at(px, py, self._work)
            min_clear = np.minimum(clear.min(axis=0), window.at(sx, sy, self._work_stob).min(axis=0)).astype(float)
            hits = clear <= threshold
            static_hit = np.asarray(hits.any(axis=0))
            first = np.full(k, len(self.times))
            if static_hit.any():
                first[static_hit] = hits[:, static_hit].argmax(axis=0)
            end_clear = clear[-1]
            t_free = self._t_prev[first]  # time of the last free sample
            end_margin = np.clip(end_clear.astype(float) - r_fp, 0.0, p.stob_cap_m)
            free_dist = speed * t_free + np.where(static_hit, 0.0, end_margin)
        escaping = c_start <= r_fp

        # eq. 12: can stop within the free distance, braking along the same path
        lim = self.limits
        t_stop = np.maximum(np.maximum(np.abs(v[:, 0]) / lim.max_ax_mps2, np.abs(v[:, 1]) / lim.max_ay_mps2),
                            np.abs(v[:, 2]) / lim.max_alpha_radps2)
        brake_dist = speed * (self.control_period_s + 0.5 * t_stop)
        eq12_ok = brake_dist <= free_dist + 1e-9

        # dynamic obstacles, predicted at constant velocity to the same steps
        if len(obstacles):
            t = self._times32[None, :]
            ox = (obstacles[:, 0:1] - pose.x).astype(dt32) + obstacles[:, 2:3].astype(dt32) * t
            oy = (obstacles[:, 1:2] - pose.y).astype(dt32) + obstacles[:, 3:4].astype(dt32) * t
            near = (np.hypot(ox, oy).min(axis=1) - obstacles[:, 4]) <= reach + r_fp + p.dyob_cap_m
            stats["relevant_obstacles"] = int(near.sum())
        else:
            near = np.zeros(0, bool)
        if near.any():
            gap = critics.dynamic_gap(px, py, self._times32, obstacles[near] - [pose.x, pose.y, 0, 0, 0],
                                      r_fp, self._work).astype(float)
        else:
            gap = np.full(k, math.inf)
        dynamic_hit = gap <= 0.0

        admissible = ~static_hit & ~dynamic_hit & eq12_ok
        stats.update(candidates=k, admissible=int(admissible.sum()), static_collisions=int(static_hit.sum()),
                     dynamic_collisions=int(dynamic_hit.sum()),
                     eq12_violations=int((~eq12_ok & ~static_hit).sum()), start_clearance_m=c_start)

        # evaluation, eqs. 13-17
        end_x = pose.x + px[-1].astype(float)
        end_y = pose.y + py[-1].astype(float)
        end_yaw = pose.yaw + v[:, 2] * horizon
        head, dev = critics.head((pose.x, pose.y), pose.yaw, end_x, end_y, end_yaw, goal,
                                 holonomic=self.holonomic, yaw_weight=p.yaw_weight,
                                 goal_radius_m=p.goal_radius_m, face_goal=p.yaw_mode == "face_goal",
                                 face_goal_min_dist_m=p.face_goal_min_dist_m)
        stob = critics.stob(min_clear, r_fp, p.stob_cap_m)
        dyob = np.clip(gap, 0.0, p.dyob_cap_m)
        velo = critics.velo((pose.x, pose.y), end_x, end_y, goal, horizon)
        w = p.sigma
        s_head = w * p.alpha_head * critics.normalise(head, admissible)
        s_stob = w * p.beta_stob * critics.normalise(stob, admissible)
        s_dyob = w * p.delta_dyob * critics.normalise(dyob, admissible)
        s_velo = w * p.gamma_velo * critics.normalise(velo, admissible)
        total = s_head + s_stob + s_dyob + s_velo
        if p.epsilon_smooth > 0:
            smooth = critics.smooth(end_x - pose.x, end_y - pose.y, self._previous)
            total = total + w * p.epsilon_smooth * critics.normalise(smooth, admissible)
        total = np.where(admissible, total, -np.inf)
        scores = DWAScores(s_head, s_stob, s_dyob, s_velo, total)
        terms = DWATerms(head_dev_rad=dev, stob_m=stob, dyob_m=dyob, velo_mps=velo, clearance_m=min_clear,
                         free_dist_m=free_dist, brake_dist_m=brake_dist)
        best = int(np.argmax(total)) if admissible.any() else -1
        return self._decide(pose, v, px, py, obstacles, near, admissible, ~static_hit & eq12_ok, gap, best,
                            escaping, scores, terms, stats)

    def _decide(self, pose: Pose2D, v: np.ndarray, px: np.ndarray, py: np.ndarray, obstacles: np.ndarray,
                near: np.ndarray, admissible: np.ndarray, evade: np.ndarray, gap: np.ndarray, best: int,
                escaping: bool, scores: DWAScores, terms: DWATerms, stats: dict) -> DWAResult:
        """The command from the evaluated candidates (``best``: the largest total, -1: none)."""
        if best < 0 and near.any() and evade.any():
            # every motion meets a moving obstacle's prediction: standing still in its way is no
            # refuge (it runs into a stopped robot too), so take the statically safe candidate
            # that overlaps its prediction least (largest gap), then the one that meets it latest
            t_hit = critics.first_contact_s(px, py, self._times32, obstacles[near] - [pose.x, pose.y, 0, 0, 0],
                                            self.footprint_radius_m)
            order = np.lexsort((np.where(evade, t_hit, -np.inf), np.where(evade, gap, -np.inf)))
            best = int(order[-1])
            twist, ok, reason = Twist2D(*v[best]), True, EVADING
            stats["evading"] = True
        elif best < 0:
            twist, ok, reason = Twist2D(), False, NO_ADMISSIBLE
        else:
            twist, ok = Twist2D(*v[best]), True
            reason = "ok (backing out of an obstacle)" if escaping else "ok"
        moved = ok and best >= 0 and math.hypot(twist.vx, twist.vy) > 0.02
        self._previous = math.atan2(float(py[-1, best]), float(px[-1, best])) if moved else None
        return DWAResult(twist=twist, ok=ok, reason=reason, candidates=v, scores=scores, terms=terms,
                         admissible=admissible, best_index=best, stats=stats, start=pose, times=self.times)

    def _compute_fused(self, pose: Pose2D, velocity: Twist2D, goal: np.ndarray, static_field: DistanceField | None,
                       points: np.ndarray | None, obstacles: np.ndarray, speed_limit_mps: float | None,
                       stats: dict) -> DWAResult:
        """:meth:`compute` in two compiled calls (:mod:`robotnav.control.fused`), the same choices
        and scores as the numpy code (a field with a rotated origin takes that code instead)."""
        from robotnav.control import fused as F

        p, c = self.params, self._constants
        allowed = math.inf
        if speed_limit_mps is not None and math.isfinite(speed_limit_mps):
            cur = math.hypot(velocity.vx, velocity.vy)
            allowed = max(float(speed_limit_mps), cur - c[F.C_MAX_ACC_XY] * self.control_period_s, 0.0)
        vel, cs = self._vel_buf, self._cs_buf
        vel[0], vel[1], vel[2] = velocity.vx, velocity.vy, velocity.wz
        cs[0], cs[1] = math.cos(pose.yaw), math.sin(pose.yaw)
        v, speed, uvw, col, h = F.prepare(vel, allowed, cs, self._kin, self.holonomic, c, self._times32,
                                          self._stob_times32)
        k = len(v)
        get = self._work.get
        sh = np.sin(h, out=get("fz_sin", h.shape))
        ch = np.cos(h, out=h)
        px, py = get("fz_px", (len(self.times), k)), get("fz_py", (len(self.times), k))
        # the scalars of critics.head, velo and smooth
        gx, gy = float(goal[0]), float(goal[1])
        d0 = math.hypot(gx - pose.x, gy - pose.y)
        bearing = math.atan2(gy - pose.y, gx - pose.x)
        far = d0 > p.face_goal_min_dist_m
        st = self._state
        st[F.S_POSE], st[F.S_POSE + 1], st[F.S_POSE + 2] = pose.x, pose.y, pose.yaw
        st[F.S_GOAL], st[F.S_GOAL + 1] = gx, gy
        sc = F.S_SCALARS
        st[sc] = self.holonomic
        st[sc + 1] = d0 <= p.goal_radius_m
        st[sc + 2] = bearing
        st[sc + 3] = bearing if (p.yaw_mode == "face_goal" and far) else pose.yaw
        st[sc + 4] = d0
        st[sc + 5] = math.nan if self._previous is None else self._previous
        if static_field is not None:
            o = static_field.origin
            st[F.S_GEOM], st[F.S_GEOM + 1], st[F.S_GEOM + 2] = static_field.resolution, o.x, o.y
            field = static_field.values
            if field.dtype != np.float64 or not field.flags.c_contiguous:
                field = np.ascontiguousarray(field, dtype=np.float64)
        else:
            st[F.S_GEOM], st[F.S_GEOM + 1], st[F.S_GEOM + 2] = p.local_resolution_m, 0.0, 0.0
            field = _NO_FIELD
        pts = _NO_POINTS if points is None else np.ascontiguousarray(points, dtype=np.float64)
        obs = np.ascontiguousarray(obstacles, dtype=np.float64)
        out, flags, near, best, c_start, n = F.cycle(v, speed, uvw, col, sh, ch, self._times32, self._t_prev, c, st,
                                                     field, static_field is not None, pts, obs, px, py)
        gap = out[F.R_GAP]
        if len(obstacles):
            stats["relevant_obstacles"] = int(n[4])
        stats.update(candidates=k, admissible=int(n[0]), static_collisions=int(n[1]), dynamic_collisions=int(n[2]),
                     eq12_violations=int(n[3]), start_clearance_m=c_start)
        scores = DWAScores(out[F.R_S_HEAD], out[F.R_S_STOB], out[F.R_S_DYOB], out[F.R_S_VELO], out[F.R_TOTAL])
        terms = DWATerms(head_dev_rad=out[F.R_DEV], stob_m=out[F.R_STOB], dyob_m=out[F.R_DYOB],
                         velo_mps=out[F.R_VELO], clearance_m=out[F.R_MIN_CLEAR], free_dist_m=out[F.R_FREE],
                         brake_dist_m=out[F.R_BRAKE])
        return self._decide(pose, v, px, py, obstacles, near, flags[0], flags[3], gap, int(best),
                            c_start <= self.footprint_radius_m, scores, terms, stats)

    def reset(self) -> None:
        """Forget the previous command (the smooth term's reference): a new goal, a recovery."""
        self._previous = None

    def _stop(self, reason: str, stats: dict, pose: Pose2D) -> DWAResult:
        self._previous = None
        z = np.zeros(0)
        return DWAResult(twist=Twist2D(), ok=False, reason=reason, candidates=np.zeros((0, 3)),
                         scores=DWAScores(z, z, z, z, z), terms=DWATerms(z, z, z, z, z, z, z),
                         admissible=np.zeros(0, bool),
                         best_index=-1, stats=stats, start=pose, times=self.times)


def _axis(current: float, step: float, lo_lim: float, hi_lim: float, n: int) -> np.ndarray:
    """``n`` samples over [current - step, current + step] ∩ [lo_lim, hi_lim] (eqs. 10-11)."""
    lo, hi = max(current - step, lo_lim), min(current + step, hi_lim)
    if lo > hi:  # outside the limits: brake towards them as hard as allowed
        lo = hi = current - step if current > hi_lim else current + step
    if n == 1 or hi - lo < 1e-12:
        return np.array([min(max(current, lo), hi)])
    return lo + (hi - lo) * (np.arange(n) / (n - 1))


def _finite_pose(pose: Pose2D, velocity: Twist2D) -> bool:
    return all(math.isfinite(a) for a in (pose.x, pose.y, pose.yaw, velocity.vx, velocity.vy, velocity.wz))


def _clean_points(points, stats: dict) -> np.ndarray | None:
    if points is None:
        return None
    pts = np.asarray(points, dtype=float)
    if pts.size == 0:
        return None
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"scan_points_xy must have shape (N, 2), got {pts.shape}")
    if np.isfinite(pts).all():  # the usual scan: no row to drop
        return pts
    good = np.isfinite(pts).all(axis=1)
    stats["dropped_points"] = int((~good).sum())
    return pts[good]


def _obstacle_row(o) -> tuple:
    """(x, y, vx, vy, radius) from a tuple, or from a track with position, velocity and radius."""
    if hasattr(o, "position") and hasattr(o, "velocity") and hasattr(o, "radius"):
        (x, y), (vx, vy) = o.position[:2], o.velocity[:2]
        return (x, y, vx, vy, o.radius)
    return tuple(o)


def _clean_obstacles(obstacles, stats: dict) -> np.ndarray:
    if isinstance(obstacles, np.ndarray):
        obs = np.asarray(obstacles, dtype=float)
    else:  # a tuple is its own row (the perceived world's rows): no attribute lookups for it
        obs = np.array([o if type(o) is tuple else _obstacle_row(o) for o in obstacles], dtype=float)
    if obs.size == 0:
        return np.zeros((0, 5))
    if obs.ndim != 2 or obs.shape[1] != 5:
        raise ValueError(f"dynamic_obstacles must be (x, y, vx, vy, radius) rows, got shape {obs.shape}")
    if not isinstance(obstacles, np.ndarray):  # rows made here: a few, usually every one good
        rows = obs.tolist()
        if all(map(math.isfinite, itertools.chain.from_iterable(rows))) and all(r[4] >= 0 for r in rows):
            stats["dropped_obstacles"] = 0
            return obs
    good = np.isfinite(obs).all(axis=1) & (obs[:, 4] >= 0)
    stats["dropped_obstacles"] = int((~good).sum())
    return obs[good]
