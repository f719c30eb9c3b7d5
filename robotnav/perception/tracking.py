"""Multi-target tracking of obstacle clusters: one constant-velocity Kalman filter per track.

State ``[x, y, vx, vy]`` in the map frame (filterpy ``KalmanFilter``; process noise from a white
acceleration of ``accel_std_mps2``). Each cycle every track is predicted to the scan time, clusters
are gated by Mahalanobis distance (``gate_chi2``) and by ``gate_max_m``, and assigned to tracks by
``scipy.optimize.linear_sum_assignment``. A cluster is measured when the beams swept it, ``dt``
before the scan's reference time; its measurement model is ``z = position + dt * velocity``, so the
sweep of the revolution does not lag the tracks. Tracks are born tentative from unassigned clusters,
confirmed after ``confirm_hits`` hits, and deleted after ``tentative_max_misses`` /
``delete_misses`` misses in a row.

A confirmed track is *moving* once its filtered speed exceeds ``moving_speed_mps`` and its filtered
position really went somewhere: over its updates of the last ``moving_window_s`` it moved at least
``moving_min_displacement_m`` and at least ``moving_speed_mps`` on average. It turns static again
when either falls below half of what it needed. Clutter the map does not know (a box) jitters about one
place, or drifts slowly as its visible faces change, and so stays static.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment

from robotnav.perception.clusters import Cluster
from robotnav.perception.params import PerceptionParams

_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
_INFEASIBLE = 1e9


@dataclasses.dataclass(frozen=True, eq=False)
class Track:
    """A tracked obstacle at time ``stamp`` (map frame; covariance of ``[x, y, vx, vy]``)."""

    id: int
    stamp: float
    position: np.ndarray
    velocity: np.ndarray
    radius: float
    covariance: np.ndarray
    confirmed: bool
    moving: bool
    hits: int
    misses: int
    age_s: float

    @property
    def speed_mps(self) -> float:
        return float(np.hypot(*self.velocity))


def _meas_var(c: Cluster, p: PerceptionParams) -> float:
    return (p.measurement_std_m + p.measurement_std_per_m * c.range_m) ** 2


def _transition(dt: float) -> np.ndarray:
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    return F


class _TrackState:
    __slots__ = ("id", "kf", "born_t", "born_xy", "t", "hits", "misses", "confirmed", "moving",
                 "radius", "history")

    def __init__(self, tid: int, t: float, c: Cluster, p: PerceptionParams) -> None:
        kf = KalmanFilter(dim_x=4, dim_z=2)
        kf.H = _H.copy()
        kf.R = np.eye(2) * _meas_var(c, p)
        kf.x = np.array([c.centre[0], c.centre[1], 0.0, 0.0])
        kf.P = np.diag([_meas_var(c, p)] * 2 + [p.initial_speed_std_mps ** 2] * 2)
        self.id, self.kf, self.born_t, self.born_xy, self.t = tid, kf, t, np.array(c.centre), t
        self.hits, self.misses, self.confirmed, self.moving = 1, 0, p.confirm_hits <= 1, False
        self.radius = c.radius
        self.history: collections.deque = collections.deque([(t, self.born_xy)])


class Tracker:
    """Tracks of the clusters handed to :meth:`update`, one call per scan."""

    def __init__(self, params: PerceptionParams) -> None:
        self.params = params
        self._tracks: list[_TrackState] = []
        self._ids = itertools.count(1)
        self._q_cache: dict[float, np.ndarray] = {}
        self.counters = {"tracks_born": 0, "tracks_confirmed": 0, "tracks_deleted": 0,
                         "assignments": 0, "clusters_too_big": 0}

    def _q(self, dt: float) -> np.ndarray:
        key = round(dt, 6)
        q = self._q_cache.get(key)
        if q is None:
            q = Q_discrete_white_noise(2, dt=dt, var=self.params.accel_std_mps2 ** 2, block_size=2,
                                       order_by_dim=False)
            if len(self._q_cache) > 64:  # scan periods are nearly constant; keep the cache small
                self._q_cache.clear()
            self._q_cache[key] = q
        return q

    def update(self, t: float, clusters: list[Cluster]) -> None:
        p = self.params
        big = [c for c in clusters if c.radius > p.max_cluster_radius_m]
        self.counters["clusters_too_big"] += len(big)
        clusters = [c for c in clusters if c.radius <= p.max_cluster_radius_m]
        for s in self._tracks:
            dt = t - s.t
            if dt > 0:
                s.kf.predict(F=_transition(dt), Q=self._q(dt))
                s.t = t
        assigned_t, assigned_c = self._associate(clusters)
        done = set(assigned_t)
        for ti, ci in zip(assigned_t, assigned_c, strict=True):
            s, c = self._tracks[ti], clusters[ci]
            H = _H.copy()
            H[0, 2] = H[1, 3] = c.dt
            s.kf.update(np.asarray(c.centre, dtype=float), R=np.eye(2) * _meas_var(c, p), H=H)
            s.hits += 1
            s.misses = 0
            s.radius += p.radius_smoothing * (c.radius - s.radius)
            s.history.append((t, s.kf.x[:2].copy()))
            while len(s.history) > 2 and t - s.history[1][0] >= p.moving_window_s:
                s.history.popleft()
        self.counters["assignments"] += len(assigned_t)
        survivors = []
        for i, s in enumerate(self._tracks):
            if i not in done:
                s.misses += 1
                limit = p.delete_misses if s.confirmed else p.tentative_max_misses
                if s.misses >= limit:
                    self.counters["tracks_deleted"] += 1
                    continue
            if not s.confirmed and s.hits >= p.confirm_hits:
                s.confirmed = True
                self.counters["tracks_confirmed"] += 1
            self._classify(s)
            survivors.append(s)
        taken = set(assigned_c)
        for ci, c in enumerate(clusters):
            if ci not in taken:
                survivors.append(_TrackState(next(self._ids), t, c, p))
                self.counters["tracks_born"] += 1
        self._tracks = survivors

    def _associate(self, clusters: list[Cluster]) -> tuple[list[int], list[int]]:
        if not self._tracks or not clusters:
            return [], []
        p = self.params
        X = np.array([s.kf.x for s in self._tracks])                       # (T, 4)
        P = np.array([s.kf.P for s in self._tracks])                       # (T, 4, 4)
        Z = np.array([c.centre for c in clusters])                        # (C, 2)
        dt = np.array([c.dt for c in clusters])[None, :, None, None]      # (1, C, 1, 1)
        rv = np.array([_meas_var(c, p) for c in clusters])[None, :, None, None]
        # a cluster seen dt before the track's time: z = position + dt * velocity
        zhat = X[:, None, :2] + dt[..., 0] * X[:, None, 2:]
        Ppp, Ppv, Pvv = P[:, None, :2, :2], P[:, None, :2, 2:], P[:, None, 2:, 2:]
        S = (Ppp + dt * (Ppv + np.swapaxes(Ppv, -1, -2)) + dt * dt * Pvv
             + np.eye(2) * rv)                                            # (T, C, 2, 2)
        y = Z[None, :, :] - zhat                                          # (T, C, 2)
        d2 = np.einsum("tci,tcij,tcj->tc", y, np.linalg.inv(S), y)
        feasible = (d2 <= p.gate_chi2) & (np.hypot(y[..., 0], y[..., 1]) <= p.gate_max_m)
        cost = np.where(feasible, d2, _INFEASIBLE)
        rows, cols = linear_sum_assignment(cost)
        ok = feasible[rows, cols]
        return rows[ok].tolist(), cols[ok].tolist()

    def _classify(self, s: _TrackState) -> None:
        p = self.params
        t_old, xy_old = s.history[0]
        span = s.t - t_old
        moved = float(np.hypot(*(s.kf.x[:2] - xy_old)))
        speed = float(np.hypot(s.kf.x[2], s.kf.x[3]))
        need = max(p.moving_min_displacement_m, p.moving_speed_mps * span)
        if s.moving:
            s.moving = speed >= 0.5 * p.moving_speed_mps and moved >= 0.5 * need
        elif s.confirmed and speed > p.moving_speed_mps:
            s.moving = moved >= need

    # queries ---------------------------------------------------------------------------------
    def _as_track(self, s: _TrackState, t: float | None = None) -> Track:
        x, P = s.kf.x, s.kf.P
        stamp = s.t
        if t is not None and t != s.t:
            dt = t - s.t
            F = _transition(dt)
            x = F @ x
            P = F @ P @ F.T + (self._q(abs(dt)) if dt > 0 else 0.0)
            stamp = t
        return Track(id=s.id, stamp=stamp, position=np.array(x[:2]), velocity=np.array(x[2:4]),
                     radius=float(s.radius), covariance=np.array(P), confirmed=s.confirmed,
                     moving=s.moving, hits=s.hits, misses=s.misses, age_s=s.t - s.born_t)

    def tracks(self) -> list[Track]:
        """Every current track (tentative, static and moving) at its last update time."""
        return [self._as_track(s) for s in self._tracks]

    def moving_tracks(self, t: float) -> list[Track]:
        """Confirmed moving tracks, predicted to time ``t``."""
        return [self._as_track(s, t) for s in self._tracks if s.confirmed and s.moving]

    def __len__(self) -> int:
        return len(self._tracks)

    def clear(self) -> None:
        self._tracks = []
