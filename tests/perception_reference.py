"""The numpy formulations the perception kernels replaced, kept as references for the tests
(``robotnav/perception/_scan_kernels.py``, ``_costmap_kernels.py``, ``_track_kernels.py``): the
kernels must give these results (bit for bit where the module says so, to rounding otherwise)."""

from __future__ import annotations

import collections
import math

import numpy as np
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update
from scipy import ndimage

from robotnav.perception.clusters import (
    _CLIP_MARGIN_M,
    _CLIP_MARGIN_PER_M,
    _CLIP_WINDOW_BEAMS,
    _RELIEF_M,
    _RELIEF_SLOPE,
    Cluster,
    ClusterResult,
)
from robotnav.perception.tracking import _maneuver_q

_EIGHT = np.ones((3, 3), dtype=bool)


# clustering (robotnav.perception.clusters.find_clusters) ------------------------------------------
def find_clusters(points, unexplained, sensor_xy, angle_increment, link_m, min_points, dt=None, d_map=None):
    """``find_clusters`` as it was (scipy's labelling, numpy's reductions)."""
    if not unexplained.any():
        return ClusterResult([], 0, 0)
    cell_m = 0.5 * link_m
    up = points[unexplained]
    lo = up.min(axis=0) - 2.5 * cell_m
    hi = up.max(axis=0) + 2.5 * cell_m
    inside = np.all((points >= lo) & (points <= hi), axis=1)
    pts = points[inside]
    unx = unexplained[inside]
    tdt = np.zeros(np.count_nonzero(unexplained)) if dt is None else dt[unexplained]
    cells = np.floor((pts - lo) / cell_m).astype(np.intp)
    shape = (int(cells[:, 1].max()) + 2, int(cells[:, 0].max()) + 2)
    raster = np.zeros(shape, dtype=bool)
    raster[cells[:, 1], cells[:, 0]] = True
    raster[1:, :] |= raster[:-1, :].copy()  # grow by one cell toward +y, then +x
    raster[:, 1:] |= raster[:, :-1].copy()
    labels, nl = ndimage.label(raster, structure=_EIGHT)
    lp = labels[cells[:, 1], cells[:, 0]]
    attached = np.zeros(nl + 1, dtype=bool)
    attached[lp[~unx]] = True

    lu, pu = lp[unx], pts[unx]
    count = np.bincount(lu, minlength=nl + 1)
    if d_map is not None and attached.any():
        attached &= ~_stands_off(pu, lu, d_map[unexplained], nl)
    present = count > 0
    n_attached = int(np.count_nonzero(present & attached))
    keep = present & ~attached & (count >= min_points)
    n_small = int(np.count_nonzero(present & ~attached & (count < min_points)))
    if not keep.any():
        return ClusterResult([], n_attached, n_small)
    sel = keep[lu]
    lu, pu, tdt = lu[sel], pu[sel], tdt[sel]
    cnt = np.maximum(count, 1)
    mean: np.ndarray = np.stack([np.bincount(lu, pu[:, 0], nl + 1), np.bincount(lu, pu[:, 1], nl + 1)], axis=-1)
    mean /= cnt[:, None]
    los = mean - np.asarray(sensor_xy, dtype=float)
    dist = np.maximum(np.hypot(los[:, 0], los[:, 1]), 1e-6)
    u = los / dist[:, None]
    nrm = np.stack([-u[:, 1], u[:, 0]], axis=-1)
    perp = np.einsum("ij,ij->i", pu - mean[lu], nrm[lu])
    pmax = np.full(nl + 1, -np.inf)
    pmin = np.full(nl + 1, np.inf)
    np.maximum.at(pmax, lu, perp)
    np.minimum.at(pmin, lu, perp)
    ids = np.flatnonzero(keep)
    radius = 0.5 * ((pmax[ids] - pmin[ids]) + dist[ids] * angle_increment)
    centre = mean[ids] + u[ids] * (radius * (math.pi / 4))[:, None]
    mdt = np.bincount(lu, tdt, nl + 1)[ids] / cnt[ids]
    clipped = _clipped(points, sensor_xy, pu, lu, ids, u, nl, angle_increment)
    clusters = [Cluster(centre=centre[i], radius=float(radius[i]), count=int(count[j]),
                        centroid=mean[j], dt=float(mdt[i]), range_m=float(dist[j]), los=u[j],
                        clipped=bool(clipped[i])) for i, j in enumerate(ids)]
    return ClusterResult(clusters, n_attached, n_small)


def _stands_off(pu: np.ndarray, lu: np.ndarray, du: np.ndarray, nl: int) -> np.ndarray:
    """Per label: do its points rise off the map by at least ``_RELIEF_M`` at a slope of at least
    ``_RELIEF_SLOPE`` (the spread of their map distances over the diagonal of their bounding box)?"""
    dmin = np.full(nl + 1, np.inf)
    dmax = np.full(nl + 1, -np.inf)
    np.minimum.at(dmin, lu, du)
    np.maximum.at(dmax, lu, du)
    lo = np.full((nl + 1, 2), np.inf)
    hi = np.full((nl + 1, 2), -np.inf)
    np.minimum.at(lo, lu, pu)
    np.maximum.at(hi, lu, pu)
    with np.errstate(invalid="ignore"):  # labels without unexplained points: inf - inf
        span = dmax - dmin
        diag = np.hypot(hi[:, 0] - lo[:, 0], hi[:, 1] - lo[:, 1])
        return (span >= _RELIEF_M) & (span >= _RELIEF_SLOPE * np.maximum(diag, 1e-6))


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _clipped(points: np.ndarray, sensor_xy, pu: np.ndarray, lu: np.ndarray, ids: np.ndarray,
             u: np.ndarray, nl: int, angle_increment: float) -> np.ndarray:
    """For each kept cluster ``ids``: is a closer return just beyond either end of its bearings?"""
    s = np.asarray(sensor_xy, dtype=float)
    centre_bearing = np.arctan2(u[:, 1], u[:, 0])                      # per label
    rel_m = pu - s
    member_rel = _wrap(np.arctan2(rel_m[:, 1], rel_m[:, 0]) - centre_bearing[lu])
    member_r = np.hypot(rel_m[:, 0], rel_m[:, 1])
    amin = np.full(nl + 1, np.inf)
    amax = np.full(nl + 1, -np.inf)
    rmin = np.full(nl + 1, np.inf)
    np.minimum.at(amin, lu, member_rel)
    np.maximum.at(amax, lu, member_rel)
    np.minimum.at(rmin, lu, member_r)
    rel = points - s
    r_all = np.hypot(rel[:, 0], rel[:, 1])
    b_all = np.arctan2(rel[:, 1], rel[:, 0])
    a = _wrap(b_all[None, :] - centre_bearing[ids][:, None])            # (K, N)
    w = _CLIP_WINDOW_BEAMS * angle_increment
    lo, hi = amin[ids][:, None], amax[ids][:, None]
    beside = ((a > hi) & (a <= hi + w)) | ((a < lo) & (a >= lo - w))
    r0 = rmin[ids][:, None]
    closer = r_all[None, :] < r0 - (_CLIP_MARGIN_M + _CLIP_MARGIN_PER_M * r0)
    return np.any(beside & closer, axis=1)


# the map's explanation (robotnav.perception.explain.unexplained) -----------------------------------
def explained_turned(field, points, sensor_xy, angles, u, along, thr):
    """The second test of ``explain.unexplained`` as it was (numpy over all turns at once)."""
    rel = points - sensor_xy
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    rx = sensor_xy[0] + c * rel[:, 0] - s * rel[:, 1]          # (2 * steps, K)
    ry = sensor_xy[1] + s * rel[:, 0] + c * rel[:, 1]
    d = field.distance_at(np.stack([rx, ry], axis=-1)).min(axis=0)
    along = np.asarray(along)[:, None, None]
    free = field.distance_at(points[None, :, :] + along * u[None, :, :]).min(axis=0) > thr
    return free | (d > thr)


# the local layer (robotnav.perception.local_layer.LocalLayer) --------------------------------------
def layer_update(layer, t: float, points_map: np.ndarray, mark: np.ndarray, sensor_map: np.ndarray,
                 angle_increment: float) -> None:
    """``LocalLayer.update`` as it was, on a ``LocalLayer`` ``layer``."""
    self = layer
    p = self.params
    pts = self.to_grid(points_map)
    sensor = self.to_grid(np.asarray(sensor_map, dtype=float).reshape(1, 2))[0]
    self.recenter(sensor)
    n = self.n
    L = self.log_odds.reshape(-1)  # a view
    if p.unseen_decay_s > 0 and self._stamp is not None and t > self._stamp:
        L *= math.exp(-(t - self._stamp) / p.unseen_decay_s)
    self._stamp = t

    hit = np.zeros(0, dtype=np.intp)
    if mark.any():
        ij = np.floor(pts[mark] / self.resolution).astype(np.intp) - self.g0
        ok = (ij[:, 0] >= 0) & (ij[:, 1] >= 0) & (ij[:, 0] < n) & (ij[:, 1] < n)
        hit = np.unique(ij[ok, 1] * n + ij[ok, 0])
    # free space is the default: only cells holding obstacle evidence need clearing
    cand = np.flatnonzero(L > 0.0)
    if cand.size:
        if hit.size:
            hit_mask = np.zeros(L.size, dtype=bool)
            hit_mask[hit] = True
            cand = cand[~hit_mask[cand]]
        cleared = cand[_free_cells(self, cand, pts, sensor, angle_increment)]
        L[cleared] = np.maximum(L[cleared] - p.miss_log_odds, 0.0)
    if hit.size:
        L[hit] = np.minimum(L[hit] + p.hit_log_odds, p.max_log_odds)
    occ = self.log_odds > p.occupied_log_odds
    if not np.array_equal(occ, self._occ):
        self.version += 1
    self._occ = occ


def _free_cells(self, cells: np.ndarray, pts: np.ndarray, sensor: np.ndarray,
                angle_increment: float) -> np.ndarray:
    """Which of the flat ``cells`` lie on a beam short of its endpoint (vectorised)."""
    if pts.shape[0] == 0:
        return np.zeros(cells.shape, dtype=bool)
    rel = pts - sensor
    ba = np.arctan2(rel[:, 1], rel[:, 0])
    br = np.hypot(rel[:, 0], rel[:, 1])
    order = np.argsort(ba)
    ba, br = ba[order], br[order]
    # bearings padded by one beam each side so every cell has a neighbour below and above
    A = np.concatenate(([ba[-1] - 2 * math.pi], ba, [ba[0] + 2 * math.pi]))
    R = np.concatenate(([br[-1]], br, [br[0]]))
    ox, oy = self.corner - sensor
    iy, ix = np.divmod(cells, self.n)
    cx = (ix + 0.5) * self.resolution + ox
    cy = (iy + 0.5) * self.resolution + oy
    ca = np.arctan2(cy, cx)
    cr = np.hypot(cx, cy)
    k = np.searchsorted(A, ca)
    np.clip(k, 1, A.size - 1, out=k)
    d_lo = ca - A[k - 1]
    d_hi = A[k] - ca
    lo = d_lo < d_hi
    rng = np.where(lo, R[k - 1], R[k])
    gap = np.where(lo, d_lo, d_hi)
    max_gap = max(math.radians(self.params.max_beam_gap_deg), 0.75 * angle_increment)
    return (gap <= max_gap) & (cr < rng - self.params.clear_margin_m)


def overlay(self, grid) -> np.ndarray:
    """``grid``-shaped mask of the grid's cells covered by an obstacle cell of the layer.

    ``grid`` must share the layer's frame (the static map). A grid cell is covered if any of
    its ``k x k`` sub-samples (``k = ceil(grid res / layer res)``) falls in an obstacle cell.
    """
    out = np.zeros(grid.shape, dtype=bool)
    if not self._occ.any():
        return out
    sres, res, n = grid.resolution, self.resolution, self.n
    x0, y0 = self.corner
    ny, nx = grid.shape
    ix_lo, ix_hi = max(0, int(math.floor(x0 / sres))), min(nx, int(math.ceil((x0 + n * res) / sres)))
    iy_lo, iy_hi = max(0, int(math.floor(y0 / sres))), min(ny, int(math.ceil((y0 + n * res) / sres)))
    if ix_lo >= ix_hi or iy_lo >= iy_hi:
        return out
    k = max(1, int(math.ceil(sres / res - 1e-9)))
    sub = (np.arange(k) + 0.5) / k
    xs = ((np.arange(ix_lo, ix_hi)[:, None] + sub[None, :]) * sres).ravel()
    ys = ((np.arange(iy_lo, iy_hi)[:, None] + sub[None, :]) * sres).ravel()
    jx = np.floor(xs / res + 1e-9).astype(np.intp) - self.g0[0]
    jy = np.floor(ys / res + 1e-9).astype(np.intp) - self.g0[1]
    okx, oky = (jx >= 0) & (jx < n), (jy >= 0) & (jy < n)
    padded = np.zeros((n + 1, n + 1), dtype=bool)
    padded[:n, :n] = self._occ
    jx = np.where(okx, jx, n)
    jy = np.where(oky, jy, n)
    samples = padded[jy[:, None], jx[None, :]]  # [sub-row, sub-col]
    h, w = iy_hi - iy_lo, ix_hi - ix_lo
    out[iy_lo:iy_hi, ix_lo:ix_hi] = samples.reshape(h, k, w, k).any(axis=(1, 3))
    return out


# the tracker's maths (robotnav.perception.tracking.Tracker._measure) -------------------------------
_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
_LOG_2PI = math.log(2.0 * math.pi)
_UNUSUAL_CHI2 = 4.0
_REVERSAL_TAUS = (0.125, 0.375, 0.625, 0.875)
_REVERSAL_KNOWN = 2.0


class Record:
    """One update of a track: what the kernels keep in a ``_Window`` row."""

    __slots__ = ("t", "z", "R", "H", "ll", "white", "x0", "P0", "t0")

    def __init__(self, t, z, R, H, ll, white, x0, P0, t0) -> None:
        self.t, self.z, self.R, self.H, self.ll, self.white = t, z, R, H, ll, white
        self.x0, self.P0, self.t0 = x0, P0, t0


def meas_h(dt: float) -> np.ndarray:
    H = _H.copy()
    H[0, 2] = H[1, 3] = dt
    return H


def transition(dt: float) -> np.ndarray:
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    return F


def loglik(y: np.ndarray, S: np.ndarray) -> tuple[float, np.ndarray]:
    l00 = math.sqrt(S[0, 0])
    l10 = S[1, 0] / l00
    l11 = math.sqrt(max(S[1, 1] - l10 * l10, 1e-18))
    w0 = y[0] / l00
    w1 = (y[1] - l10 * w0) / l11
    return -0.5 * (w0 * w0 + w1 * w1) - math.log(l00 * l11) - _LOG_2PI, np.array([w0, w1])


def kalman_update(x, P, z, R, H):
    """filterpy ``KalmanFilter.update``'s arithmetic (Joseph form)."""
    y = z - H @ x
    PHT = P @ H.T
    S = H @ PHT + R
    K = PHT @ np.linalg.inv(S)
    x = x + K @ y
    I_KH = np.eye(4) - K @ H
    return x, I_KH @ P @ I_KH.T + K @ R @ K.T


def _reversed(x, P, dt, frac, q, speed_std):
    a = (2.0 * frac - 1.0) * dt
    J = np.eye(4)
    J[0, 2] = J[1, 3] = a
    J[2, 2] = J[3, 3] = -1.0
    Pn = J @ P @ J.T + q
    Pn[2, 2] += speed_std * speed_std
    Pn[3, 3] += speed_std * speed_std
    return J @ x, Pn


class Maths:
    """``Tracker._measure`` and its reversal hypotheses as they were (filterpy and numpy)."""

    def __init__(self, p, q) -> None:
        self.p, self._q = p, q
        self._log_maneuver = float(np.log(p.maneuver_prior))
        self._log_no_maneuver = float(np.log1p(-p.maneuver_prior - p.reversal_prior))
        self._log_reversal = float(np.log(p.reversal_prior)) if p.reversal_prior > 0 else -np.inf

    def measure(self, x_p, P_p, x_upd, P_upd, t_prev, recent: collections.deque, t, z, R, H, outside,
                moving, partial):
        """Returns (hypothesis name, x, P, x_upd, P_upd) and appends to ``recent``."""
        p = self.p
        y = z - H @ x_p
        ll0, w0 = loglik(y, H @ P_p @ H.T + R)
        best_ll, best = (-np.inf, None) if outside else (ll0 + self._log_no_maneuver, "none")
        unusual = outside or w0 @ w0 > _UNUSUAL_CHI2
        acc = w0.copy()
        for m, rec in enumerate(reversed(recent), start=2):
            if unusual or rec.white is None:
                break
            acc += rec.white
            unusual = float(acc @ acc) / m > _UNUSUAL_CHI2
        if unusual:
            std = p.maneuver_speed_change_std_mps
            P1 = P_p + _maneuver_q(t - t_prev, std)
            ll1, _ = loglik(y, H @ P1 @ H.T + R)
            if ll1 + self._log_maneuver > best_ll:
                best_ll, best = ll1 + self._log_maneuver, ("since last", x_p, P1, ll1)
            for j in range(1, len(recent) + 1):
                recs = list(recent)[-j:]
                x, P = recs[0].x0, recs[0].P0
                ll_new = ll_old = 0.0
                t_at = recs[0].t0
                for i, rec in enumerate(recs):
                    dt = rec.t - t_at
                    Q = self._q(dt) + (_maneuver_q(dt, std) if i == 0 else 0.0)
                    x, P = kf_predict(x, P, transition(dt), Q)
                    ll_i, _ = loglik(rec.z - rec.H @ x, rec.H @ P @ rec.H.T + rec.R)
                    x, P = kf_update(x, P, rec.z, rec.R, rec.H)
                    ll_new += ll_i
                    ll_old += rec.ll
                    t_at = rec.t
                dt = t - t_at
                x, P = kf_predict(x, P, transition(dt), self._q(dt))
                llz, _ = loglik(z - H @ x, H @ P @ H.T + R)
                total = ll_new - ll_old + llz + self._log_maneuver
                if total > best_ll:
                    best_ll, best = total, ("before", x, P, llz)
        if unusual and moving and not partial and self._log_reversal > -np.inf:
            rev = self._reversal(x_upd, P_upd, t_prev, recent, t, z, R, H)
            if rev[3] > best_ll:
                best_ll, best = rev[3], ("reversal", rev[0], rev[1], rev[2])
        x, P = x_p, P_p
        if best == "none":
            ll, kind = ll0, "none"
        else:
            assert isinstance(best, tuple)
            kind, x, P, ll = best
            recent.clear()
        x, P = kalman_update(x, P, z, R, H)
        recent.append(Record(t, z, R, H, ll, w0 if best == "none" else None, x_upd, P_upd, t_prev))
        return kind, x, P

    def _reversal(self, x_upd, P_upd, t_upd, recent, t, z, R, H):
        recent = list(recent)
        best = (None, None, -np.inf, -np.inf)
        for j in range(len(recent) + 1):
            recs = recent[len(recent) - j:]
            if recs:
                x0, P0, t0 = recs[0].x0, recs[0].P0, recs[0].t0
            else:
                x0, P0, t0 = x_upd, P_upd, t_upd
            if x0[2:] @ x0[2:] < _REVERSAL_KNOWN ** 2 * (P0[2, 2] + P0[3, 3]):
                continue
            steps = [(rec.t, rec.z, rec.R, rec.H) for rec in recs] + [(t, z, R, H)]
            ll_old = sum(rec.ll for rec in recs)
            runs = [self._refilter_reversed(x0, P0, t0, steps, frac) for frac in _REVERSAL_TAUS]
            lls = [r[2] for r in runs]
            score = (float(np.logaddexp.reduce(lls)) - math.log(len(runs)) - ll_old
                     + self._log_reversal)
            if score > best[3]:
                x, P, _, llz = runs[int(np.argmax(lls))]
                best = (x, P, llz, score)
        return best

    def _refilter_reversed(self, x, P, t_at, steps, frac):
        ll_all = ll = 0.0
        for i, (ti, zi, Ri, Hi) in enumerate(steps):
            dt = ti - t_at
            if i == 0:
                x, P = _reversed(x, P, dt, frac, self._q(dt), self.p.reversal_speed_std_mps)
            else:
                x, P = kf_predict(x, P, transition(dt), self._q(dt))
            ll, _ = loglik(zi - Hi @ x, Hi @ P @ Hi.T + Ri)
            ll_all += ll
            if i < len(steps) - 1:
                x, P = kf_update(x, P, zi, Ri, Hi)
            t_at = ti
        return x, P, ll_all, ll


def gate(X, P, Z, dt, R, gate_chi2, gate_max_m):
    """``Tracker._gate`` as it was."""
    dt4 = dt[None, :, None, None]
    zhat = X[:, None, :2] + dt4[..., 0] * X[:, None, 2:]
    Ppp, Ppv, Pvv = P[:, None, :2, :2], P[:, None, :2, 2:], P[:, None, 2:, 2:]
    S = Ppp + dt4 * (Ppv + np.swapaxes(Ppv, -1, -2)) + dt4 * dt4 * Pvv + R[None, :, :, :]
    y = Z[None, :, :] - zhat
    d2 = np.einsum("tci,tcij,tcj->tc", y, np.linalg.inv(S), y)
    feasible = (d2 <= gate_chi2) & (np.hypot(y[..., 0], y[..., 1]) <= gate_max_m)
    return d2, feasible


# moving or static (robotnav.perception.tracking.Tracker._classify) ------------------------------
def classify(hist, x, t, moving, confirmed, p, clipped_factor=2.0):
    """``Tracker._classify`` as it was, on a list of (time, position, clipped, radius) updates:
    whether the track is moving now."""
    if len(hist) < 2:
        return moving
    xy = x[:2]
    ages = t - np.array([h[0] for h in hist])
    dist = np.hypot(*(xy - np.array([h[1] for h in hist])).T)
    radii = np.array([h[3] for h in hist])
    r_max = float(radii.max())
    extent = p.moving_min_displacement_per_radius * r_max + (r_max - radii)
    need = np.maximum(np.maximum(p.moving_min_displacement_m, extent), p.moving_speed_mps * ages)
    if not moving:
        need = need * np.where([h[2] or hist[-1][2] for h in hist], clipped_factor, 1.0)
    k = int(np.argmax(dist / need))
    moved, need_k = float(dist[k]), float(need[k])
    speed = float(np.hypot(x[2], x[3]))
    if moving:
        return moved >= 0.5 * need_k or speed >= p.moving_speed_mps
    if confirmed and speed > p.moving_speed_mps:
        return moved >= need_k
    return moving


def meas_cov(c, p):
    """``tracking._meas_cov`` as it was (numpy outer products)."""
    R = np.eye(2) * (p.measurement_std_m + p.measurement_std_per_m * c.range_m) ** 2
    if c.clipped and c.los is not None and p.clipped_extra_std_m > 0:
        u = np.asarray(c.los, dtype=float)
        n = np.array([-u[1], u[0]])
        R += p.clipped_extra_std_m ** 2 * np.outer(n, n) + p.clipped_extra_radial_std_m ** 2 * np.outer(u, u)
    return R


def merged(X, Z, radius, confirmed):
    """``Tracker._associate``'s merged clusters and free tracks as they were (numpy)."""
    inside = (np.hypot(X[:, None, 0] - Z[None, :, 0], X[:, None, 1] - Z[None, :, 1])
              <= radius[None, :]) & confirmed[:, None]
    merged_c = np.flatnonzero(inside.sum(axis=0) >= 2)
    return inside.sum(axis=0) >= 2, ~inside[:, merged_c].any(axis=1)
