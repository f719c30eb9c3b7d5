"""Multi-target tracking of obstacle clusters: one constant-velocity Kalman filter per track.

State ``[x, y, vx, vy]`` in the map frame (process noise from a white acceleration of
``accel_std_mps2``, filterpy's ``Q_discrete_white_noise``; the filter's maths are compiled kernels,
:mod:`robotnav.perception._track_kernels`). Each cycle every track is predicted to the scan time, clusters
are gated by Mahalanobis distance (``gate_chi2``) and by ``gate_max_m``, and assigned to tracks by
``scipy.optimize.linear_sum_assignment``. A cluster is measured when the beams swept it, ``dt``
before the scan's reference time; its measurement model is ``z = position + dt * velocity``, so the
sweep of the revolution does not lag the tracks. Its noise grows with range; a cluster partly hidden
behind something closer (``Cluster.clipped``) gets ``clipped_extra_std_m`` more across the line of
sight and ``clipped_extra_radial_std_m`` along it (its visible part, hence its centre, changes as
the occluder's edge sweeps across the object), and its radius is not used. A cluster seen smaller
than its confirmed track gets the difference of the radii as more noise (its centre is off by up to
that: part of it hidden or explained by the map). A cluster holding the
predicted centres of two or more confirmed tracks is two objects seen as one: it updates none of
them (they coast) and starts no track.

Maneuvers. People stop, start and turn round at once, far harder than the constant-velocity model's
gentle process noise allows: after a reversal at 1.2 m/s the prediction is 0.24 m off within one
scan. The maneuver model: the velocity jumped by about ``maneuver_speed_change_std_mps`` per axis at
an unknown moment of an interval ``dt``, which adds ``s^2 [[dt^2/3, dt/2], [dt/2, 1]]`` per axis to
the covariance. Tracks and clusters the normal assignment left over are assigned again under it
(reaching back over the last ``_WINDOW`` updates). At each update the hypotheses "no maneuver",
"a jump since the last update" and "a jump before one of the last ``_WINDOW`` updates" (those
measurements, which the normal model partly absorbed, are filtered again from the state before
them) are weighed by likelihood against a prior ``maneuver_prior``; the maneuver hypotheses are
only tried when the whitened innovation, alone or summed with the previous ones, is unusual. The
winner's update re-estimates the velocity, and the velocity variance it leaves lets the next scans
settle it. A jump of unknown size needs several scans to be measured, so a reversal (people pacing
turn round on the spot) has hypotheses of its own, weighed against ``reversal_prior``: the velocity
turned to ``-v`` (give or take ``reversal_speed_std_mps``) at one of four moments of the interval,
since the last update or before one of the last ``_WINDOW`` (the moment marginalised; the likeliest
one's state kept); it knows the new velocity from the first scan that shows the turn.

Why not an IMM (one filter per motion model, mixed at every scan): one was built and measured on
``lab_dynamic`` (velocity RMSE 0.31 / 0.35 / 0.32 on seeds 7 / 1 / 2 against 0.26 / 0.33 / 0.26
for this filter without reversals). A reversal late in an interval moves the walker little, so
the reversal model keeps some weight after every scan and the mixture pulls every velocity toward
zero (0.24-0.26 m/s RMSE more than 0.5 s after a turn, against 0.05-0.06), and its wider mixed
covariance lets wrong clusters through the gate. Deciding between hypotheses only when the
innovation is unusual keeps the steady state a plain Kalman filter's.

Tracks are born tentative from unassigned clusters, confirmed after ``confirm_hits`` hits, and
deleted after ``tentative_max_misses`` / ``delete_misses`` misses in a row.

A confirmed track is *moving* once its filtered speed exceeds ``moving_speed_mps`` and its filtered
position really went somewhere: some position of its updates in the last ``moving_window_s`` lies at
least ``moving_min_displacement_m`` away, and at least ``moving_speed_mps`` times that position's age
(the farthest one, not the oldest, so a walker who just turned round stays moving); twice that when
either end is a clipped view. It turns static again when that displacement falls below half of what
it needed and its speed below ``moving_speed_mps``. Only measurements decide: a track that is not seen keeps its class.
Clutter the map does not know (a box) jitters about one place, or drifts slowly as its visible faces
change, and so stays static.
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
from filterpy.common import Q_discrete_white_noise
from scipy.optimize import linear_sum_assignment

from robotnav.perception import _track_kernels as _k
from robotnav.perception.clusters import Cluster
from robotnav.perception.params import PerceptionParams

_INFEASIBLE = 1e9
_WINDOW = 3             # updates back in which a maneuver may have begun
_CLIPPED_MOVE_FACTOR = 2.0
_NO_Q = np.zeros((4, 4))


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


def _meas_cov(c: Cluster, p: PerceptionParams) -> np.ndarray:
    """Measurement covariance of a cluster centre (2 x 2): isotropic, plus across the line of
    sight when the cluster is clipped (written out on floats: numpy's overhead on a 2 x 2 was
    its whole cost)."""
    v = _meas_var(c, p)
    if c.clipped and c.los is not None and p.clipped_extra_std_m > 0:
        u0, u1 = (float(a) for a in c.los)
        n0, n1 = -u1, u0  # across the line of sight
        e, er = p.clipped_extra_std_m ** 2, p.clipped_extra_radial_std_m ** 2
        off = 0.0 + (e * (n0 * n1) + er * (u0 * u1))
        return np.array([[v + (e * (n0 * n0) + er * (u0 * u0)), off],
                         [off, v + (e * (n1 * n1) + er * (u1 * u1))]])
    return np.array([[v, 0.0], [0.0, v]])


def _maneuver_q(dt, std: float) -> np.ndarray:
    """Covariance (..., 4, 4) of a velocity jump of ``std`` per axis at a uniform moment in ``dt``."""
    dt = np.asarray(dt, dtype=float)
    v = std * std
    Q = np.zeros(dt.shape + (4, 4))
    Q[..., 0, 0] = Q[..., 1, 1] = v * dt * dt / 3.0
    Q[..., 0, 2] = Q[..., 2, 0] = Q[..., 1, 3] = Q[..., 3, 1] = v * dt / 2.0
    Q[..., 2, 2] = Q[..., 3, 3] = v
    return Q


class _Window:
    """A track's last ``_WINDOW`` updates, oldest first (arrays :func:`_track_kernels.measure`
    reads and appends to): what was measured, its log-likelihood and whitened innovation under the
    model it was filtered with, the state before its prediction and the process noise of its
    interval (to filter it again)."""

    __slots__ = ("n", "s", "z", "white", "R", "x0", "P0", "Q")

    def __init__(self) -> None:
        w = _WINDOW
        self.n = 0
        self.s = np.zeros((w, _k.N_SCALARS))   # t, dt of its cluster, ll, t0, white known
        self.z, self.white = np.zeros((w, 2)), np.zeros((w, 2))
        self.R, self.x0 = np.zeros((w, 2, 2)), np.zeros((w, 4))
        self.P0, self.Q = np.zeros((w, 4, 4)), np.zeros((w, 4, 4))

    def __len__(self) -> int:
        return self.n

    @property
    def t0(self) -> float:
        """When the state its oldest record was predicted from was filtered."""
        return float(self.s[0, _k.T0])


class _History:
    """A track's updates in the last ``moving_window_s`` (and at least two): time, filtered
    position, clipped (1/0) and radius, rows ``lo:hi`` of arrays that :func:`_track_kernels.classify`
    reads. Rows dropped at the front are reclaimed when the arrays fill up."""

    __slots__ = ("t", "x", "y", "clip", "r", "lo", "hi")

    def __init__(self, capacity: int = 16) -> None:
        self.t, self.x, self.y = np.zeros(capacity), np.zeros(capacity), np.zeros(capacity)
        self.clip, self.r = np.zeros(capacity), np.zeros(capacity)
        self.lo = self.hi = 0

    def __len__(self) -> int:
        return self.hi - self.lo

    def append(self, t: float, x: float, y: float, clipped: bool, radius: float) -> None:
        if self.hi == self.t.size:
            n, lo = self.hi - self.lo, self.lo
            cap = self.t.size * (2 if 2 * n > self.t.size else 1)
            for name in ("t", "x", "y", "clip", "r"):
                old = getattr(self, name)
                new = old if cap == old.size else np.zeros(cap)
                new[:n] = old[lo:lo + n]
                setattr(self, name, new)
            self.lo, self.hi = 0, n
        i = self.hi
        self.t[i], self.x[i], self.y[i], self.clip[i], self.r[i] = t, x, y, 1.0 if clipped else 0.0, radius
        self.hi = i + 1

    def prune(self, t: float, window_s: float) -> None:
        """Drop the oldest while the second oldest is ``window_s`` or more before ``t``."""
        while self.hi - self.lo > 2 and t - self.t[self.lo + 1] >= window_s:
            self.lo += 1


class _TrackState:
    __slots__ = ("id", "x", "P", "born_t", "t", "t_upd", "hits", "misses", "confirmed", "moving",
                 "radius", "history", "recent", "x_upd", "P_upd")

    def __init__(self, tid: int, t: float, c: Cluster, p: PerceptionParams) -> None:
        R = _meas_cov(c, p)
        self.x = np.array([c.centre[0], c.centre[1], 0.0, 0.0])
        self.P = np.zeros((4, 4))
        self.P[:2, :2] = R
        self.P[2, 2] = self.P[3, 3] = p.initial_speed_std_mps ** 2
        self.id, self.born_t, self.t, self.t_upd = tid, t, t, t
        self.hits, self.misses, self.confirmed, self.moving = 1, 0, p.confirm_hits <= 1, False
        self.radius = c.radius
        self.history = _History()  # its updates' times, positions, clipped views and radii
        self.history.append(t, float(c.centre[0]), float(c.centre[1]), c.clipped, c.radius)
        self.recent = _Window()  # the last updates
        self.x_upd, self.P_upd = self.x.copy(), self.P.copy()  # the state right after it


class Tracker:
    """Tracks of the clusters handed to :meth:`update`, one call per scan."""

    def __init__(self, params: PerceptionParams) -> None:
        self.params = params
        self._tracks: list[_TrackState] = []
        self._ids = itertools.count(1)
        self._q_cache: dict[float, np.ndarray] = {}
        self._log_maneuver = float(np.log(params.maneuver_prior))
        self._log_no_maneuver = float(np.log1p(-params.maneuver_prior - params.reversal_prior))
        self._log_reversal = float(np.log(params.reversal_prior)) if params.reversal_prior > 0 else -np.inf
        self.counters = {"tracks_born": 0, "tracks_confirmed": 0, "tracks_deleted": 0,
                         "assignments": 0, "maneuvers": 0, "reversals": 0,
                         "clusters_too_big": 0, "clusters_clipped": 0, "clusters_merged": 0,
                         "clusters_fragment": 0}
        _k.warm_up()  # compiled once per machine (``robotnav warmup``), loaded from the cache after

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
        self.counters["clusters_clipped"] += sum(1 for c in clusters if c.clipped)
        for s in self._tracks:
            dt = t - s.t
            if dt > 0:
                _k.predict(s.x, s.P, dt, self._q(dt))
                s.t = t
        R = [_meas_cov(c, p) for c in clusters]
        pairs, outside, merged = self._associate(t, clusters, R)
        self.counters["clusters_merged"] += len(merged)
        done = set()
        for ti, ci in pairs:
            s, c = self._tracks[ti], clusters[ci]
            # seen smaller than it is (part of it hidden or explained by the map): its seen centre
            # is off by up to the difference
            short = s.radius - c.radius if s.confirmed and not c.clipped else 0.0
            Rc = R[ci] + np.eye(2) * short * short if short > 0 else R[ci]
            self._measure(s, t, np.asarray(c.centre, dtype=float), Rc, c.dt,
                          outside=ti in outside, partial=c.clipped)
            s.hits += 1
            s.misses = 0
            if not c.clipped:
                s.radius += p.radius_smoothing * (c.radius - s.radius)
            s.history.append(t, float(s.x[0]), float(s.x[1]), c.clipped, s.radius if c.clipped else c.radius)
            s.history.prune(t, p.moving_window_s)
            done.add(ti)
        self.counters["assignments"] += len(pairs)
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
            if i in done:
                self._classify(s)
            survivors.append(s)
        taken = {ci for _, ci in pairs} | merged
        fresh = [ci for ci in range(len(clusters)) if ci not in taken]
        for ci in self._fragments(fresh, clusters, survivors):
            fresh.remove(ci)
            self.counters["clusters_fragment"] += 1
        for ci in fresh:
            survivors.append(_TrackState(next(self._ids), t, clusters[ci], p))
            self.counters["tracks_born"] += 1
        self._tracks = survivors

    @staticmethod
    def _fragments(fresh: list[int], clusters: list[Cluster], tracks: list[_TrackState]) -> list[int]:
        """The clusters of ``fresh`` that overlap the disc of a confirmed track: a piece of that
        object (it split, part of it hidden or explained), not a new one (two objects' discs do
        not overlap); they start no track."""
        conf = [s for s in tracks if s.confirmed]
        if not fresh or not conf:
            return []
        xy = np.array([s.x[:2] for s in conf])                                # (T, 2)
        rad = np.array([s.radius for s in conf])
        z = np.array([clusters[ci].centre for ci in fresh])                   # (F, 2)
        rz = np.array([clusters[ci].radius for ci in fresh])
        d = np.hypot(z[:, None, 0] - xy[None, :, 0], z[:, None, 1] - xy[None, :, 1])
        hit = (d < rad[None, :] + rz[:, None]).any(axis=1)
        return [ci for ci, h in zip(fresh, hit.tolist(), strict=True) if h]

    def _measure(self, s: _TrackState, t: float, z: np.ndarray, R: np.ndarray, hdt: float,
                 outside: bool, partial: bool = False) -> None:
        """Update ``s`` (already predicted to ``t``) with ``z``, seen ``hdt`` before ``t``,
        deciding whether it maneuvered (:func:`robotnav.perception._track_kernels.measure`).

        Hypotheses, weighed by likelihood with a prior ``maneuver_prior`` for a maneuver: none
        (the normal model; not when only the maneuver gate took the pair, ``outside``); a
        velocity jump since the last update; a jump in the interval before one of the last
        ``_WINDOW`` updates, which the normal model then partly absorbed (those measurements are
        filtered again from the state before it); a reversal, for a moving track, from a state
        whose velocity is known (a speed of ``_REVERSAL_KNOWN`` std's or more), seen whole
        (``partial``: part of the cluster hidden, whose centre slides as the occluder's edge sweeps
        across it, which a reversal would explain and amplify). A reversal turns the velocity
        round (``v`` to about ``-v``) at one of ``_REVERSAL_TAUS`` of the interval before this
        update or before one of the last ``_WINDOW`` (those measurements filtered again); its score
        is the log-likelihood of the measurements (the moment marginalised, the re-filtered ones
        against their old likelihood) plus the prior's log. The maneuver hypotheses are tried only
        when the innovation, alone or summed with the previous ones (whitened), is unusual."""
        p = self.params
        w = s.recent
        kind, w.n = _k.measure(
            s.x, s.P, s.x_upd, s.P_upd, s.t_upd, t, z, np.ascontiguousarray(R), float(hdt),
            self._q(t - s.t_upd), outside, s.moving and not partial and self._log_reversal > -np.inf,
            self._log_no_maneuver, self._log_maneuver, self._log_reversal,
            p.maneuver_speed_change_std_mps, p.reversal_speed_std_mps,
            w.n, w.s, w.z, w.white, w.R, w.x0, w.P0, w.Q)
        if kind != _k.NONE:
            self.counters["maneuvers"] += 1
            self.counters["reversals"] += kind == _k.REVERSAL
        s.t_upd = t

    def _associate(self, t: float, clusters: list[Cluster], R: list[np.ndarray]
                   ) -> tuple[list[tuple[int, int]], set[int], set[int]]:
        """(track, cluster) pairs, the tracks whose pair only the maneuver gate found, and the
        clusters that hold two or more confirmed tracks (merged: not used, see the module doc)."""
        if not self._tracks or not clusters:
            return [], set(), set()
        X = np.array([s.x for s in self._tracks])                          # (T, 4)
        P = np.array([s.P for s in self._tracks])                          # (T, 4, 4)
        Z = np.array([c.centre for c in clusters])                        # (C, 2)
        dt = np.array([c.dt for c in clusters])
        Rs = np.array(R)                                                  # (C, 2, 2)
        # two objects close together, seen as one cluster: its centre is neither's
        many, free = _k.merged(X, Z, np.array([c.radius for c in clusters]),
                               np.array([s.confirmed for s in self._tracks]))
        merged_c = np.flatnonzero(many)
        use_t = np.flatnonzero(free)
        use_c = np.flatnonzero(~many)
        if not len(use_t) or not len(use_c):
            return [], set(), set(merged_c.tolist())
        first = self._assign(*self._gate(X[use_t], P[use_t], Z[use_c], dt[use_c], Rs[use_c]))
        pairs = [(int(use_t[a]), int(use_c[b])) for a, b in first]
        taken_t, taken_c = {a for a, _ in pairs}, {b for _, b in pairs}
        free_t = np.array([i for i in use_t.tolist() if i not in taken_t], dtype=np.intp)
        free_c = np.array([i for i in use_c.tolist() if i not in taken_c], dtype=np.intp)
        if not len(free_t) or not len(free_c):
            return pairs, set(), set(merged_c.tolist())
        # wide enough for a jump before the last update too
        since = np.array([t - (s.recent.t0 if s.recent.n else s.t_upd)
                          for s in (self._tracks[i] for i in free_t)])
        Pm = P[free_t] + _maneuver_q(since, self.params.maneuver_speed_change_std_mps)
        extra = self._assign(*self._gate(X[free_t], Pm, Z[free_c], dt[free_c], Rs[free_c]))
        pairs += [(int(free_t[a]), int(free_c[b])) for a, b in extra]
        return pairs, {int(free_t[a]) for a, _ in extra}, set(merged_c.tolist())

    def _gate(self, X: np.ndarray, P: np.ndarray, Z: np.ndarray, dt: np.ndarray,
              R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mahalanobis distances (T, C) of clusters from tracks, and which pairs pass the gate
        (a cluster seen dt before the track's time: z = position + dt * velocity)."""
        p = self.params
        return _k.gate(np.ascontiguousarray(X), np.ascontiguousarray(P), np.ascontiguousarray(Z),
                       np.ascontiguousarray(dt, dtype=float), np.ascontiguousarray(R), p.gate_chi2,
                       p.gate_max_m)

    @staticmethod
    def _assign(d2: np.ndarray, feasible: np.ndarray) -> list[tuple[int, int]]:
        rows, cols = linear_sum_assignment(np.where(feasible, d2, _INFEASIBLE))
        ok = feasible[rows, cols]
        return list(zip(rows[ok].tolist(), cols[ok].tolist(), strict=True))

    def _classify(self, s: _TrackState) -> None:
        """Moving or static (the rule of the module doc): how far the track got from a position
        of its window against what that position's age needs, twice that to become moving from or
        to a clipped view (its centre drifts as the occluder's edge sweeps across the object), and
        at least a multiple of its size (the centre of what the lidar sees of a standing object
        slides by up to about its radius as the robot walks round it, and by as much as its seen
        radius grew since: coming out from behind something). One compiled call
        (:func:`robotnav.perception._track_kernels.classify`)."""
        p = self.params
        h = s.history
        s.moving = bool(_k.classify(h.t, h.x, h.y, h.clip, h.r, h.lo, h.hi, s.x, s.t, s.moving, s.confirmed,
                                    p.moving_min_displacement_m, p.moving_min_displacement_per_radius,
                                    p.moving_speed_mps, _CLIPPED_MOVE_FACTOR))

    # queries ---------------------------------------------------------------------------------
    def _as_track(self, s: _TrackState, t: float | None = None) -> Track:
        if t is not None and t != s.t:  # predicted: new arrays, the track's own
            dt = t - s.t
            x, P = _k.predicted(s.x, s.P, dt, self._q(abs(dt)) if dt > 0 else _NO_Q)
            stamp = t
        else:  # copies: the filter's state changes in place
            x, P, stamp = s.x.copy(), s.P.copy(), s.t
        return Track(id=s.id, stamp=stamp, position=x[:2], velocity=x[2:4],
                     radius=float(s.radius), covariance=P, confirmed=s.confirmed,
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
