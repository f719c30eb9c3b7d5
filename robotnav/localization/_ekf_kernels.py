"""The EKF's predict and gated update as compiled kernels (numba, ``cache=True``).

On 7 x 7 matrices numpy's cost is its call overhead, not arithmetic: filterpy's update is some
twenty array calls (plus ``scipy.linalg.inv``'s argument checks and a ``deepcopy`` of z), a
prediction a dozen more, ~0.1-0.2 ms per measurement on the development machine, and a cycle fuses
four to six measurements. Each kernel here is one call of a few microseconds doing the same maths
in plain loops:

- :func:`predict`: the mecanum motion model (mid-step heading), ``F P F^T + Q`` with the process
  noise of :func:`robotnav.localization.ekf.process_noise`, symmetrised;
- :func:`update`: ``S = H P H^T + R``, ``K = P H^T S^-1``, the (angle-wrapped) innovation, the
  Joseph-form covariance, the squared Mahalanobis distance and the gate, then the yaw wrapped and
  the covariance symmetrised and tested for positive definiteness (a Cholesky factorisation).

The sums run in a different order from BLAS, so results agree with the numpy formulation to
rounding (~1e-16 relative), not bit for bit. With ``NUMBA_DISABLE_JIT=1`` it runs as plain Python.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.compiled import kernel

TWO_PI = 2.0 * math.pi

#: :func:`update`'s status codes
GATED, FUSED, NOT_PD, NOT_FINITE = 0, 1, 2, 3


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
def _symmetrise(P):
    """Replace ``P`` (in place) by (P + P^T) / 2; whether every entry is finite."""
    n = P.shape[0]
    finite = True
    for i in range(n):
        for j in range(i, n):
            v = (P[i, j] + P[j, i]) * 0.5
            P[i, j] = v
            P[j, i] = v
            if not math.isfinite(v):
                finite = False
    return finite


@kernel
def wrap(a):
    """``math.remainder(a, 2 pi)`` (exact: fmod is exact, and so is the one subtraction after it,
    by Sterbenz's lemma); a tie gives +pi, the codebase's (-pi, pi]."""
    r = np.fmod(a, TWO_PI)
    if r > math.pi:
        r -= TWO_PI
    elif r <= -math.pi:
        r += TWO_PI
    return r


@kernel
def predict(x, P, dt, accel_std, alpha_std, bias_walk, pose_walk, yaw_walk):
    """``(x', P', finite)`` after ``dt`` seconds; ``P'`` symmetrised."""
    n = 7
    vx, vy, wz = x[3], x[4], x[5]
    th_m = x[2] + 0.5 * wz * dt
    c = math.cos(th_m)
    s = math.sin(th_m)
    xn = x.copy()
    xn[0] += dt * (c * vx - s * vy)
    xn[1] += dt * (s * vx + c * vy)
    xn[2] = wrap(x[2] + wz * dt)
    dx_dth = -dt * (s * vx + c * vy)
    dy_dth = dt * (c * vx - s * vy)
    F = np.eye(n)
    F[0, 2] = dx_dth
    F[0, 3] = dt * c
    F[0, 4] = -dt * s
    F[0, 5] = 0.5 * dt * dx_dth
    F[1, 2] = dy_dth
    F[1, 3] = dt * s
    F[1, 4] = dt * c
    F[1, 5] = 0.5 * dt * dy_dth
    F[2, 5] = dt
    # F P F^T
    Pn = _mm(_mm(F, P), F.T)
    # + Q (process_noise)
    qa = accel_std * accel_std * dt
    qw = alpha_std * alpha_std * dt
    h = 0.5 * dt
    pp = h * h * qa + pose_walk * pose_walk * dt
    Pn[0, 0] += pp
    Pn[1, 1] += pp
    Pn[2, 2] += h * h * qw + yaw_walk * yaw_walk * dt
    Pn[0, 3] += h * c * qa
    Pn[3, 0] += h * c * qa
    Pn[0, 4] += -h * s * qa
    Pn[4, 0] += -h * s * qa
    Pn[1, 3] += h * s * qa
    Pn[3, 1] += h * s * qa
    Pn[1, 4] += h * c * qa
    Pn[4, 1] += h * c * qa
    Pn[2, 5] += h * qw
    Pn[5, 2] += h * qw
    Pn[3, 3] += qa
    Pn[4, 4] += qa
    Pn[5, 5] += qw
    Pn[6, 6] += bias_walk * bias_walk * dt
    return xn, Pn, _symmetrise(Pn)


@kernel
def _positive_definite(A):
    """Whether the Cholesky factorisation of the symmetric ``A`` succeeds (LAPACK's dpotrf test)."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        ljj = math.sqrt(d)
        L[j, j] = ljj
        for i in range(j + 1, n):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            L[i, j] = acc / ljj
    return True


@kernel
def update(x, P, H, z, R, angle_index, threshold):
    """Fuse ``z = H x`` (noise ``R``; component ``angle_index`` an angle, -1 for none) unless its
    squared Mahalanobis distance exceeds ``threshold`` (negative: no gate).

    Returns ``(status, d2, x', P')``: status GATED (x, P returned unchanged), FUSED, NOT_PD (fused,
    but P' is not positive definite: the caller repairs it) or NOT_FINITE (P' has a NaN/inf)."""
    n = x.shape[0]
    m = H.shape[0]
    PHT = _mm(P, H.T)
    S = np.zeros((m, m))
    for i in range(m):
        for j in range(m):
            acc = R[i, j]
            for k in range(n):
                acc += H[i, k] * PHT[k, j]
            S[i, j] = acc
    if m == 1:  # LAPACK's inverse of a 1 x 1 matrix is 1 / s, without its call
        if S[0, 0] == 0.0:
            raise np.linalg.LinAlgError("Matrix is singular to machine precision.")
        SI = np.empty((1, 1))
        SI[0, 0] = 1.0 / S[0, 0]
    else:
        SI = np.linalg.inv(S)  # raises LinAlgError when S is singular
    K = _mm(PHT, SI)
    y = np.zeros(m)
    for i in range(m):
        acc = 0.0
        for k in range(n):
            acc += H[i, k] * x[k]
        y[i] = z[i] - acc
    if angle_index >= 0:
        y[angle_index] = wrap(y[angle_index])
    if m == 1:
        d2 = y[0] * y[0] / S[0, 0]
    else:
        d2 = 0.0
        for i in range(m):
            acc = 0.0
            for k in range(m):
                acc += SI[i, k] * y[k]
            d2 += y[i] * acc
    if threshold >= 0.0 and not d2 <= threshold:
        return GATED, d2, x, P
    xn = x.copy()
    for i in range(n):
        acc = 0.0
        for k in range(m):
            acc += K[i, k] * y[k]
        xn[i] += acc
    xn[2] = wrap(xn[2])
    # Joseph form: (I - K H) P (I - K H)^T + K R K^T
    A = np.eye(n) - _mm(K, H)
    AP = _mm(A, P)
    KR = _mm(K, R)
    Pn = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += AP[i, k] * A[j, k]
            for k in range(m):
                acc += KR[i, k] * K[j, k]
            Pn[i, j] = acc
    finite = _symmetrise(Pn)
    for i in range(n):
        if not math.isfinite(xn[i]):
            finite = False
    if not finite:
        return NOT_FINITE, d2, xn, Pn
    if not _positive_definite(Pn):
        return NOT_PD, d2, xn, Pn
    return FUSED, d2, xn, Pn


@kernel
def predict_update(x, P, dt, accel_std, alpha_std, bias_walk, pose_walk, yaw_walk, H, z, R, rstd, rel_std,
                   angle_index, threshold):
    """:func:`predict` over ``dt`` (none when ``dt`` <= 0), then :func:`update`, in one call.

    With ``rel_std`` >= 0 the noise is ``diag((rstd + rel_std |v|)^2)``, ``v`` the predicted
    twist's components (the wheel odometry's slip noise, scaled by the filter's speed), else
    ``R``. Returns ``(predicted, status, d2, xp, Pp, x', P')``: ``predicted`` 1 (predicted), 0
    (``dt`` <= 0) or -1 (the prediction was not finite: ``xp, Pp`` are ``x, P``), the state the
    update started from, and :func:`update`'s results. Raises as :func:`update` does."""
    predicted = 0
    xp, Pp = x, P
    if dt > 0.0:
        xq, Pq, finite = predict(x, P, dt, accel_std, alpha_std, bias_walk, pose_walk, yaw_walk)
        if finite:
            xp, Pp, predicted = xq, Pq, 1
        else:
            predicted = -1
    if rel_std >= 0.0:
        m = rstd.shape[0]
        Rm = np.zeros((m, m))
        for i in range(m):
            sd = rstd[i] + rel_std * abs(xp[3 + i])
            Rm[i, i] = sd * sd
    else:
        Rm = R.copy()
    status, d2, xn, Pn = update(xp, Pp, H, z, Rm, angle_index, threshold)
    return predicted, status, d2, xp, Pp, xn, Pn


def warm_up() -> None:
    """Compile (or load from the cache) before the first control cycle needs it."""
    x = np.zeros(7)
    P = np.eye(7)
    predict(x, P, 0.01, 1.0, 1.0, 1e-3, 1e-3, 1e-3)
    for m, ai in ((1, -1), (3, -1), (3, 2), (1, 0)):
        H = np.zeros((m, 7))
        for i in range(m):
            H[i, i] = 1.0
        H.setflags(write=False)  # the models' H are read-only
        update(x, P, H, np.zeros(m), np.eye(m), ai, -1.0)
        for rel in (-1.0, 0.1):
            predict_update(x, P, 0.01, 1.0, 1.0, 1e-3, 1e-3, 1e-3, H, np.zeros(m), np.eye(m), np.ones(m),
                           rel, ai, -1.0)
