"""The tracker's Kalman maths as compiled kernels (numba, ``cache=True``).

On 4 x 4 matrices numpy's cost is its call overhead: filterpy's predict and update are a dozen
array calls each, and a maneuver decision (:meth:`robotnav.perception.tracking.Tracker._measure`)
filters up to three updates again under a dozen hypotheses: 2-5 ms for one scan on the
development machine. Each kernel here does the same maths in plain loops in one call:

- :func:`predict`: the constant-velocity prediction ``F x``, ``F P F^T + Q``, in place;
- :func:`measure`: a track's update with one cluster, deciding whether it maneuvered (the
  hypotheses of the tracking module's doc), then the Kalman update and the record of it kept in
  the track's window of recent updates (arrays of :class:`robotnav.perception.tracking._Window`);
- :func:`gate`: Mahalanobis distances of clusters from tracks and which pairs pass the gate;
- :func:`merged`: the clusters that hold two or more confirmed tracks, and the tracks outside them;
- :func:`classify`: whether a track is moving, from the positions of its recent updates (the
  rule of the tracking module's doc; the same arithmetic as its numpy formulation, bit for bit).

The sums run in a different order from BLAS and a 2 x 2 inverse is written out, so results agree
with the numpy formulation (``tests/test_perception_track_kernels.py`` keeps one) to rounding
(~1e-15 relative), not bit for bit. With ``NUMBA_DISABLE_JIT=1`` it runs as plain Python.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.compiled import kernel

_LOG_2PI = math.log(2.0 * math.pi)
_UNUSUAL_CHI2 = 4.0     # below this (whitened, summed innovations) no maneuver is considered
_REVERSAL_TAUS = (0.125, 0.375, 0.625, 0.875)  # moments of a reversal tried, fractions of the interval
_REVERSAL_KNOWN = 2.0   # a reversal is tried from a state whose speed is this many std's or more

#: :func:`measure`'s hypotheses (its return value)
NONE, SINCE_LAST, BEFORE, REVERSAL = 0, 1, 2, 3

# columns of a window's scalar record array
T, HDT, LL, T0, WHITE_OK = 0, 1, 2, 3, 4
N_SCALARS = 5


@kernel
def _mm(X, Y):
    """``X @ Y``, each entry summed in index order from 0.0."""
    out = np.zeros((X.shape[0], Y.shape[1]))
    for i in range(X.shape[0]):
        for j in range(Y.shape[1]):
            acc = 0.0
            for k in range(X.shape[1]):
                acc += X[i, k] * Y[k, j]
            out[i, j] = acc
    return out


@kernel
def predicted(x, P, dt, Q):
    """``(F x, F P F^T + Q)`` of the constant-velocity model over ``dt`` (new arrays)."""
    xn = np.empty(4)
    xn[0] = x[0] + dt * x[2]
    xn[1] = x[1] + dt * x[3]
    xn[2] = x[2]
    xn[3] = x[3]
    FP = np.empty((4, 4))
    for j in range(4):
        FP[0, j] = P[0, j] + dt * P[2, j]
        FP[1, j] = P[1, j] + dt * P[3, j]
        FP[2, j] = P[2, j]
        FP[3, j] = P[3, j]
    Pn = np.empty((4, 4))
    for i in range(4):
        Pn[i, 0] = FP[i, 0] + dt * FP[i, 2] + Q[i, 0]
        Pn[i, 1] = FP[i, 1] + dt * FP[i, 3] + Q[i, 1]
        Pn[i, 2] = FP[i, 2] + Q[i, 2]
        Pn[i, 3] = FP[i, 3] + Q[i, 3]
    return xn, Pn


@kernel
def predict(x, P, dt, Q):
    """:func:`predicted` into ``x`` and ``P`` (in place)."""
    xn, Pn = predicted(x, P, dt, Q)
    x[:] = xn
    P[:, :] = Pn


@kernel
def _h(hdt):
    """The measurement model of a cluster seen ``hdt`` before the track's time."""
    H = np.zeros((2, 4))
    H[0, 0] = H[1, 1] = 1.0
    H[0, 2] = H[1, 3] = hdt
    return H


@kernel
def _innovation(x, P, z, R, hdt):
    """``y = z - H x`` and ``S = H P H^T + R``."""
    y = np.empty(2)
    y[0] = z[0] - (x[0] + hdt * x[2])
    y[1] = z[1] - (x[1] + hdt * x[3])
    H = _h(hdt)
    S = _mm(_mm(H, P), H.T)
    for i in range(2):
        for j in range(2):
            S[i, j] += R[i, j]
    return y, S


@kernel
def loglik(y, S):
    """Log-likelihood of innovation ``y`` (2,) with covariance ``S`` (2 x 2), and ``y`` whitened
    by the Cholesky factor of ``S``."""
    l00 = math.sqrt(S[0, 0])
    l10 = S[1, 0] / l00
    l11 = math.sqrt(max(S[1, 1] - l10 * l10, 1e-18))
    w0 = y[0] / l00
    w1 = (y[1] - l10 * w0) / l11
    w = np.empty(2)
    w[0] = w0
    w[1] = w1
    return -0.5 * (w0 * w0 + w1 * w1) - math.log(l00 * l11) - _LOG_2PI, w


@kernel
def _updated(x, P, z, R, hdt):
    """The Kalman update with ``z`` (Joseph form), new arrays."""
    y, S = _innovation(x, P, z, R, hdt)
    H = _h(hdt)
    PHT = _mm(P, H.T)                                                 # (4, 2)
    det = S[0, 0] * S[1, 1] - S[0, 1] * S[1, 0]
    SI = np.empty((2, 2))
    SI[0, 0] = S[1, 1] / det
    SI[0, 1] = -S[0, 1] / det
    SI[1, 0] = -S[1, 0] / det
    SI[1, 1] = S[0, 0] / det
    K = _mm(PHT, SI)                                                 # (4, 2)
    xn = np.empty(4)
    for i in range(4):
        xn[i] = x[i] + (K[i, 0] * y[0] + K[i, 1] * y[1])
    IKH = -_mm(K, H)
    for i in range(4):
        IKH[i, i] += 1.0
    A = _mm(_mm(IKH, P), IKH.T)
    B = _mm(_mm(K, R), K.T)
    return xn, A + B


@kernel
def maneuver_q(dt, std):
    """Covariance (4, 4) of a velocity jump of ``std`` per axis at a uniform moment in ``dt``."""
    v = std * std
    Q = np.zeros((4, 4))
    Q[0, 0] = Q[1, 1] = v * dt * dt / 3.0
    Q[0, 2] = Q[2, 0] = Q[1, 3] = Q[3, 1] = v * dt / 2.0
    Q[2, 2] = Q[3, 3] = v
    return Q


@kernel
def _reversed(x, P, dt, frac, Q, speed_std):
    """``x``, ``P`` predicted over ``dt`` with the velocity turned round at ``frac * dt``."""
    a = (2.0 * frac - 1.0) * dt
    J = np.eye(4)
    J[0, 2] = J[1, 3] = a
    J[2, 2] = J[3, 3] = -1.0
    Pn = _mm(_mm(J, P), J.T) + Q
    Pn[2, 2] += speed_std * speed_std
    Pn[3, 3] += speed_std * speed_std
    xn = np.empty(4)
    for i in range(4):
        acc = 0.0
        for k in range(4):
            acc += J[i, k] * x[k]
        xn[i] = acc
    return xn, Pn


@kernel
def _logaddexp(a, b):
    if a == b:
        return a + math.log(2.0)
    d = a - b
    if d > 0:
        return a + math.log1p(math.exp(-d))
    if d <= 0:
        return b + math.log1p(math.exp(d))
    return d  # nan


@kernel
def _refilter_reversed(x, P, t_at, first, n, rs, rz, rR, rQ, t, z, R, hdt, Q_last, frac, speed_std):
    """The window's records ``first..n-1`` and then ``z`` filtered again from ``x``, ``P`` at
    ``t_at`` under a reversal at ``frac`` of the first interval: the state predicted to ``t`` (not
    updated with ``z``), the log-likelihood of all the measurements, and of ``z`` alone."""
    ll_all = 0.0
    ll = 0.0
    m = n - first + 1
    for i in range(m):
        last = i == m - 1
        if last:
            ti, zi, Ri, hi, Qi = t, z, R, hdt, Q_last
        else:
            k = first + i
            ti, zi, Ri, hi, Qi = rs[k, T], rz[k], rR[k], rs[k, HDT], rQ[k]
        dt = ti - t_at
        if i == 0:
            x, P = _reversed(x, P, dt, frac, Qi, speed_std)
        else:
            x, P = predicted(x, P, dt, Qi)
        y, S = _innovation(x, P, zi, Ri, hi)
        ll, _ = loglik(y, S)
        ll_all += ll
        if not last:
            x, P = _updated(x, P, zi, Ri, hi)
        t_at = ti
    return x, P, ll_all, ll


@kernel
def measure(x, P, x_upd, P_upd, t_upd, t, z, R, hdt, Q_last, outside, reversal_ok,
            log_no, log_man, log_rev, std, speed_std, n, rs, rz, rw, rR, rx0, rP0, rQ):
    """Update the track ``x``, ``P`` (predicted to ``t``; in place) with ``z`` (covariance ``R``,
    seen ``hdt`` before ``t``), deciding whether it maneuvered (see the tracking module's doc).

    ``x_upd``, ``P_upd``, ``t_upd``: the state right after the last update (in place: becomes the
    new one); ``Q_last``: the process noise over ``t - t_upd``; ``outside``: only the maneuver
    gate took the pair; ``reversal_ok``: a reversal may be tried (a moving track, seen whole, with
    a non-zero prior). The window (``n`` records, oldest first, capacity ``rs.shape[0]``): scalars
    ``rs`` (columns ``T``, ``HDT``, ``LL``, ``T0``, ``WHITE_OK``), measurement ``rz``, whitened
    innovation ``rw``, noise ``rR``, state before its prediction ``rx0``, ``rP0``, process noise
    of its interval ``rQ``; updated in place. Returns ``(hypothesis, n)``: the winner (``NONE``,
    ``SINCE_LAST``, ``BEFORE``, ``REVERSAL``) and the window's new length."""
    t_prev = t_upd
    y, S = _innovation(x, P, z, R, hdt)
    ll0, w0 = loglik(y, S)
    if outside:
        best_ll, best = -np.inf, NONE - 1
    else:
        best_ll, best = ll0 + log_no, NONE
    bx, bP, bll = x, P, ll0
    unusual = outside or (w0[0] * w0[0] + w0[1] * w0[1]) > _UNUSUAL_CHI2
    a0, a1 = w0[0], w0[1]
    m = 2
    for k in range(n - 1, -1, -1):
        if unusual or rs[k, WHITE_OK] == 0.0:
            break
        a0 += rw[k, 0]
        a1 += rw[k, 1]
        unusual = (a0 * a0 + a1 * a1) / m > _UNUSUAL_CHI2
        m += 1
    if unusual:
        P1 = P + maneuver_q(t - t_prev, std)
        y1, S1 = _innovation(x, P1, z, R, hdt)
        ll1, _ = loglik(y1, S1)
        if ll1 + log_man > best_ll:
            best_ll, best, bx, bP, bll = ll1 + log_man, SINCE_LAST, x, P1, ll1
        for j in range(1, n + 1):
            first = n - j
            xj, Pj, t_at = rx0[first], rP0[first], rs[first, T0]
            ll_new = 0.0
            ll_old = 0.0
            for k in range(first, n):
                dt = rs[k, T] - t_at
                Q = rQ[k] + maneuver_q(dt, std) if k == first else rQ[k]
                xj, Pj = predicted(xj, Pj, dt, Q)
                yk, Sk = _innovation(xj, Pj, rz[k], rR[k], rs[k, HDT])
                ll_k, _ = loglik(yk, Sk)
                xj, Pj = _updated(xj, Pj, rz[k], rR[k], rs[k, HDT])
                ll_new += ll_k
                ll_old += rs[k, LL]
                t_at = rs[k, T]
            xj, Pj = predicted(xj, Pj, t - t_at, Q_last)
            yz, Sz = _innovation(xj, Pj, z, R, hdt)
            llz, _ = loglik(yz, Sz)
            total = ll_new - ll_old + llz + log_man
            if total > best_ll:
                best_ll, best, bx, bP, bll = total, BEFORE, xj, Pj, llz
    if unusual and reversal_ok:
        rev_score = -np.inf
        for j in range(n + 1):
            first = n - j
            if j > 0:
                x0, P0, t0 = rx0[first], rP0[first], rs[first, T0]
            else:
                x0, P0, t0 = x_upd, P_upd, t_upd
            if x0[2] * x0[2] + x0[3] * x0[3] < _REVERSAL_KNOWN ** 2 * (P0[2, 2] + P0[3, 3]):
                continue  # the velocity it would turn round is not known
            ll_old = 0.0
            for k in range(first, n):
                ll_old += rs[k, LL]
            lse = -np.inf
            top = -np.inf
            rx, rP, rllz = x0, P0, 0.0
            for frac in _REVERSAL_TAUS:
                xr, Pr, ll_all, llz = _refilter_reversed(x0.copy(), P0.copy(), t0, first, n, rs, rz, rR,
                                                         rQ, t, z, R, hdt, Q_last, frac, speed_std)
                lse = ll_all if lse == -np.inf else _logaddexp(lse, ll_all)
                if ll_all > top:
                    top, rx, rP, rllz = ll_all, xr, Pr, llz
            score = lse - math.log(len(_REVERSAL_TAUS)) - ll_old + log_rev
            if score > rev_score:
                rev_score = score
                if score > best_ll:
                    best_ll, best, bx, bP, bll = score, REVERSAL, rx, rP, rllz
    if best != NONE:
        n = 0  # filtered again: the old records no longer describe this state
    xn, Pn = _updated(bx, bP, z, R, hdt)
    # the record of this update, the oldest dropped when the window is full
    if n == rs.shape[0]:
        for k in range(n - 1):
            rs[k] = rs[k + 1]
            rz[k] = rz[k + 1]
            rw[k] = rw[k + 1]
            rR[k] = rR[k + 1]
            rx0[k] = rx0[k + 1]
            rP0[k] = rP0[k + 1]
            rQ[k] = rQ[k + 1]
        n -= 1
    rs[n, T] = t
    rs[n, HDT] = hdt
    rs[n, LL] = ll0 if best == NONE else bll
    rs[n, T0] = t_prev
    rs[n, WHITE_OK] = 1.0 if best == NONE else 0.0
    rz[n] = z
    rw[n] = w0
    rR[n] = R
    rx0[n] = x_upd
    rP0[n] = P_upd
    rQ[n] = Q_last
    x[:] = xn
    P[:, :] = Pn
    x_upd[:] = xn
    P_upd[:, :] = Pn
    return best, n + 1


@kernel
def gate(X, P, Z, dt, R, gate_chi2, gate_max_m):
    """Mahalanobis distances (T, C) of clusters ``Z`` (seen ``dt`` before the tracks' time, noise
    ``R``) from tracks ``X``, ``P``, and which pairs pass the gate (chi2 and distance)."""
    nt, nc = X.shape[0], Z.shape[0]
    d2 = np.empty((nt, nc))
    ok = np.empty((nt, nc), dtype=np.bool_)
    for a in range(nt):
        for b in range(nc):
            h = dt[b]
            y0 = Z[b, 0] - (X[a, 0] + h * X[a, 2])
            y1 = Z[b, 1] - (X[a, 1] + h * X[a, 3])
            # S = H P H^T + R with H = [I, h I], summed as numpy does: Ppp + h (Ppv + Ppv^T) + h^2 Pvv + R
            s00 = P[a, 0, 0] + h * (P[a, 0, 2] + P[a, 0, 2]) + h * h * P[a, 2, 2] + R[b, 0, 0]
            s01 = P[a, 0, 1] + h * (P[a, 0, 3] + P[a, 1, 2]) + h * h * P[a, 2, 3] + R[b, 0, 1]
            s10 = P[a, 1, 0] + h * (P[a, 1, 2] + P[a, 0, 3]) + h * h * P[a, 3, 2] + R[b, 1, 0]
            s11 = P[a, 1, 1] + h * (P[a, 1, 3] + P[a, 1, 3]) + h * h * P[a, 3, 3] + R[b, 1, 1]
            det = s00 * s11 - s01 * s10
            v = (y0 * (s11 * y0 - s01 * y1) + y1 * (s00 * y1 - s10 * y0)) / det
            d2[a, b] = v
            ok[a, b] = v <= gate_chi2 and math.hypot(y0, y1) <= gate_max_m
    return d2, ok


@kernel
def merged(X, Z, radius, confirmed):
    """Clusters (centres ``Z``, radii ``radius``) holding the predicted centres of two or more
    confirmed tracks (``X``, ``confirmed``), and the tracks none of those clusters holds: two
    masks, (C,) and (T,)."""
    nt, nc = X.shape[0], Z.shape[0]
    inside = np.zeros((nt, nc), dtype=np.bool_)
    count = np.zeros(nc, dtype=np.int64)
    for a in range(nt):
        if confirmed[a]:
            for b in range(nc):
                if np.hypot(X[a, 0] - Z[b, 0], X[a, 1] - Z[b, 1]) <= radius[b]:
                    inside[a, b] = True
                    count[b] += 1
    many = count >= 2
    free_t = np.ones(nt, dtype=np.bool_)
    for a in range(nt):
        for b in range(nc):
            if inside[a, b] and many[b]:
                free_t[a] = False
    return many, free_t


@kernel
def classify(ht, hx, hy, hclip, hr, lo, hi, x, t, moving, confirmed, min_disp_m, disp_per_radius,
             speed_mps, clipped_factor):
    """Whether a track at ``x`` (time ``t``) is moving, from the rows ``lo:hi`` of its update
    history (time, filtered position, clipped 1/0, radius); ``moving`` is what it was.

    The farthest a history position lies, against what that position's age needs (at least
    ``min_disp_m``, a multiple of the largest radius seen plus how much the radius grew since, and
    ``speed_mps`` times the age; ``clipped_factor`` times that to become moving from or to a
    clipped view); the first of the largest ratios decides, as ``np.argmax`` picks it."""
    if hi - lo < 2:
        return moving
    r_max = hr[lo]
    for i in range(lo + 1, hi):
        if hr[i] > r_max:
            r_max = hr[i]
    last_clipped = hclip[hi - 1] != 0.0
    k = -1
    best = 0.0
    moved = need_k = 0.0
    for i in range(lo, hi):
        d = np.hypot(x[0] - hx[i], x[1] - hy[i])
        need = max(max(min_disp_m, disp_per_radius * r_max + (r_max - hr[i])), speed_mps * (t - ht[i]))
        if not moving and (hclip[i] != 0.0 or last_clipped):
            need = need * clipped_factor
        ratio = d / need
        if k < 0 or ratio > best or (ratio != ratio and best == best):
            k, best, moved, need_k = i, ratio, d, need
    speed = np.hypot(x[2], x[3])
    if moving:  # either will do: the speed passes through zero when a walker turns round
        return moved >= 0.5 * need_k or speed >= speed_mps
    if confirmed and speed > speed_mps:
        return moved >= need_k
    return moving


def warm_up() -> None:
    """Compile (or load from the cache) before the first scan needs it."""
    x, P = np.zeros(4), np.eye(4)
    Q = np.eye(4) * 1e-3
    predict(x, P, 0.1, Q)
    predicted(x, P, 0.1, Q)  # the tracker's re-filtering calls it too
    w = 3
    rs, rz, rw = np.zeros((w, N_SCALARS)), np.zeros((w, 2)), np.zeros((w, 2))
    rR, rx0, rP0, rQ = np.zeros((w, 2, 2)), np.zeros((w, 4)), np.zeros((w, 4, 4)), np.zeros((w, 4, 4))
    measure(x, P, x.copy(), P.copy(), 0.0, 0.1, np.zeros(2), np.eye(2), 0.0, Q, True, True,
            -0.2, -3.0, -2.3, 1.5, 0.08, 0, rs, rz, rw, rR, rx0, rP0, rQ)
    gate(np.zeros((1, 4)), np.eye(4)[None], np.zeros((1, 2)), np.zeros(1), np.eye(2)[None], 9.21, 0.8)
    merged(np.zeros((2, 4)), np.zeros((1, 2)), np.ones(1), np.ones(2, dtype=np.bool_))
    h = np.zeros(4)
    classify(h, h, h, h, h, 0, 2, x, 0.1, False, True, 0.3, 1.0, 0.25, 2.0)
