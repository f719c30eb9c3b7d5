"""The filter core: an EKF with a mecanum motion model and a gate.

State (``N_STATE`` = 7): map-frame pose x, y (m), yaw (rad), body twist vx, vy (m/s), wz (rad/s)
and the gyro's z bias bg (rad/s). The motion model holds the body twist constant over a step and
integrates the pose at the mid-step heading (exact for straight lines and in-place rotation,
second order otherwise); the twist and bias follow random walks driven by white acceleration.

Every measurement the localiser uses is linear in this state (odometry twist, gyro rate, yaw, a
full pose), so each is a constant ``H`` with an optional wrapped-angle component. The update
(the Joseph form, as filterpy's) and the prediction are compiled kernels
(:mod:`robotnav.localization._ekf_kernels`: on 7 x 7 matrices numpy's per-call overhead was the
whole cost); :func:`propagate` and :func:`process_noise` are the prediction's numpy reference
(tests/test_ekf_kernels.py compares them, and the update with filterpy's). The filter holds its
own state: filterpy's ``ExtendedKalmanFilter`` was only its container by then, and importing
``filterpy.kalman`` imports ``scipy.stats`` (~0.75 s of the start and ~50 MB here, ten times the
time on a Pi 3B+); ``robotnav bench localization`` keeps filterpy's EKF as its baseline. The gate
uses the innovation and its covariance the update computes. After each update the covariance is
symmetrised and, if a Cholesky factorisation fails, its eigenvalues are floored; a prediction
(``F P F^T + Q``) keeps it positive definite, so it is only symmetrised and checked for overflow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.linalg.lapack import dpotrf

from robotnav.localization import _ekf_kernels as _k

X, Y, YAW, VX, VY, WZ, BG = range(7)
N_STATE = 7
EIG_FLOOR = 1e-12


def _make_residual(angle_index: int | None):
    if angle_index is None:
        return np.subtract

    def residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        y = np.subtract(a, b)
        y[angle_index] = math.remainder(float(y[angle_index]), 2.0 * math.pi)
        return y

    return residual


@dataclass(frozen=True)
class LinearModel:
    """A measurement ``z = H x`` whose component ``angle_index`` (if any) is an angle."""

    name: str
    H: np.ndarray
    angle_index: int | None = None
    # z - Hx, the angle component wrapped; set in __post_init__
    residual: Callable[[np.ndarray, np.ndarray], np.ndarray] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.H.setflags(write=False)
        object.__setattr__(self, "residual", _make_residual(self.angle_index))

    @property
    def dim(self) -> int:
        return self.H.shape[0]


def _rows(*cols: tuple[int, ...]) -> np.ndarray:
    h = np.zeros((len(cols), N_STATE))
    for i, idx in enumerate(cols):
        for j in idx:
            h[i, j] = 1.0
    return h


ODOM = LinearModel("odom", _rows((VX,), (VY,), (WZ,)))
GYRO = LinearModel("gyro", _rows((WZ, BG)))
YAW_ONLY = LinearModel("mag", _rows((YAW,)), angle_index=0)
POSE = LinearModel("pose", _rows((X,), (Y,), (YAW,)), angle_index=2)


@dataclass(frozen=True)
class ProcessNoise:
    accel_std_mps2: float
    alpha_std_radps2: float
    gyro_bias_walk_radps: float
    pose_walk_m: float
    yaw_walk_rad: float


def propagate(x: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The motion model: new state, its Jacobian F, and cos/sin of the mid-step heading."""
    vx, vy, wz = x[VX], x[VY], x[WZ]
    th_m = x[YAW] + 0.5 * wz * dt
    c, s = math.cos(th_m), math.sin(th_m)
    xn = x.copy()
    xn[X] += dt * (c * vx - s * vy)
    xn[Y] += dt * (s * vx + c * vy)
    xn[YAW] = math.remainder(x[YAW] + wz * dt, 2.0 * math.pi)
    dx_dth = -dt * (s * vx + c * vy)
    dy_dth = dt * (c * vx - s * vy)
    F = np.eye(N_STATE)
    F[X, YAW] = dx_dth
    F[X, VX] = dt * c
    F[X, VY] = -dt * s
    F[X, WZ] = 0.5 * dt * dx_dth
    F[Y, YAW] = dy_dth
    F[Y, VX] = dt * s
    F[Y, VY] = dt * c
    F[Y, WZ] = 0.5 * dt * dy_dth
    F[YAW, WZ] = dt
    return xn, F, c, s


def process_noise(noise: ProcessNoise, dt: float, c: float, s: float) -> np.ndarray:
    """Q for a step of ``dt``: a velocity kick spread over the step, plus small random walks.

    ``Q = G diag(qa, qa, qw) G^T + walks``, where G maps a body-velocity kick to the state: the
    velocity itself and half a step of its displacement (rotated by the mid-step heading c, s).
    """
    qa = noise.accel_std_mps2 ** 2 * dt
    qw = noise.alpha_std_radps2 ** 2 * dt
    h = 0.5 * dt
    q = np.zeros((N_STATE, N_STATE))
    pp = h * h * qa                       # position block: h^2 qa R R^T = h^2 qa I
    q[X, X] = q[Y, Y] = pp + noise.pose_walk_m ** 2 * dt
    q[YAW, YAW] = h * h * qw + noise.yaw_walk_rad ** 2 * dt
    q[X, VX] = q[VX, X] = h * c * qa
    q[X, VY] = q[VY, X] = -h * s * qa
    q[Y, VX] = q[VX, Y] = h * s * qa
    q[Y, VY] = q[VY, Y] = h * c * qa
    q[YAW, WZ] = q[WZ, YAW] = h * qw
    q[VX, VX] = q[VY, VY] = qa
    q[WZ, WZ] = qw
    q[BG, BG] = noise.gyro_bias_walk_radps ** 2 * dt
    return q


def repair_covariance(P: np.ndarray) -> tuple[np.ndarray, bool]:
    """Symmetrise ``P``; if it is not positive definite, floor its eigenvalues. Returns (P, repaired)."""
    P = (P + P.T) * 0.5
    if not np.isfinite(P).all():
        raise np.linalg.LinAlgError("covariance is not finite")
    if dpotrf(P, lower=1, clean=0)[1] == 0:  # LAPACK Cholesky succeeded: positive definite
        return P, False
    w, v = np.linalg.eigh(P)
    floor = max(EIG_FLOOR, 1e-12 * float(np.max(np.abs(w))))
    return (v * np.maximum(w, floor)) @ v.T, True


_NO_STD = np.zeros(0)      # predict_and_update without relative noise: no standard deviations
_NO_R = np.zeros((0, 0))   # ... and with it: no matrix


class MecanumEKF:
    """An EKF with the mecanum process model (``predict_dt``) and a gated update.

    ``x`` (``N_STATE``) and ``P`` (``N_STATE`` x ``N_STATE``, identity at first) are its state and
    covariance; the owner may set both."""

    def __init__(self, noise: ProcessNoise) -> None:
        self.x = np.zeros(N_STATE)
        self.P = np.eye(N_STATE)
        self.noise = noise
        self.repairs = 0
        _k.warm_up()  # compiled once per machine (``robotnav warmup``), loaded from the cache after

    def predict_dt(self, dt: float) -> None:
        """Propagate state and covariance over ``dt`` seconds (``dt`` > 0): one compiled call
        (:func:`robotnav.localization._ekf_kernels.predict`)."""
        # F P F^T + Q stays positive definite when P is (it is repaired after every update):
        # symmetrised and checked for overflow only
        nz = self.noise
        xn, P, finite = _k.predict(self.x, self.P, dt, nz.accel_std_mps2, nz.alpha_std_radps2,
                                   nz.gyro_bias_walk_radps, nz.pose_walk_m, nz.yaw_walk_rad)
        if not finite:
            raise np.linalg.LinAlgError("covariance is not finite")
        self.x, self.P = xn, P

    def innovation(self, z: np.ndarray, model: LinearModel, R: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """(y, S, d^2): residual, its covariance and squared Mahalanobis distance (no update)."""
        H = model.H
        y = model.residual(z, H @ self.x)
        S = H @ self.P @ H.T + R
        d2 = float(y @ np.linalg.solve(S, y))
        return y, S, d2

    def gated_update(self, z: np.ndarray, model: LinearModel, R: np.ndarray,
                     threshold: float | None) -> tuple[bool, float]:
        """Fuse ``z`` unless its Mahalanobis d^2 exceeds ``threshold``. Returns (fused, d^2).

        One compiled call (:func:`robotnav.localization._ekf_kernels.update`: Joseph form, wrapped
        residual, the gate on the innovation it computes anyway); a covariance that comes out not
        positive definite is repaired here. Raises ``np.linalg.LinAlgError`` if S is singular or
        the result is not finite; the caller restores its snapshot.
        """
        H = model.H
        ai = -1 if model.angle_index is None else model.angle_index
        status, d2, x, P = _k.update(self.x, self.P, H, np.asarray(z, dtype=float), np.asarray(R, dtype=float),
                                     ai, -1.0 if threshold is None else float(threshold))
        return self._apply(status, d2, x, P), d2

    def predict_and_update(self, dt: float, z: np.ndarray, model: LinearModel, R: np.ndarray,
                           rel_std: float | None, threshold: float | None) -> tuple[int, bool, bool]:
        """:meth:`predict_dt` (if ``dt`` > 0) and :meth:`gated_update` in one compiled call
        (:func:`robotnav.localization._ekf_kernels.predict_update`); ``rel_std`` not None: ``R``
        is the noise's standard deviations, each grown by ``rel_std`` times the predicted twist's
        component (the wheel odometry's slip noise). Returns ``(predicted, fused, failed)``:
        ``predicted`` as the kernel's (a prediction that is not finite is dropped and the update
        made on the state before it; the caller counts it), ``failed`` when the update came out
        not finite (or not repairable), where :meth:`gated_update` raises; the filter then holds
        the state the update started from. Raises, with the filter untouched, when the update's
        innovation covariance is singular."""
        nz = self.noise
        ai = -1 if model.angle_index is None else model.angle_index
        R = np.asarray(R, dtype=float)
        rstd, rel, Rm = (R, float(rel_std), _NO_R) if rel_std is not None else (_NO_STD, -1.0, R)
        predicted, status, d2, xp, Pp, x, P = _k.predict_update(
            self.x, self.P, dt, nz.accel_std_mps2, nz.alpha_std_radps2, nz.gyro_bias_walk_radps, nz.pose_walk_m,
            nz.yaw_walk_rad, model.H, np.asarray(z, dtype=float), Rm, rstd, rel, ai,
            -1.0 if threshold is None else float(threshold))
        self.x, self.P = xp, Pp
        try:
            return predicted, self._apply(status, d2, x, P), False
        except (np.linalg.LinAlgError, ValueError, FloatingPointError):
            return predicted, False, True  # not finite, or not repairable: the predicted state stays

    def _apply(self, status: int, d2: float, x: np.ndarray, P: np.ndarray) -> bool:
        """Take the update kernel's result: whether it was fused (raises LinAlgError if it is not
        finite; a covariance not positive definite is repaired)."""
        if status == _k.GATED:
            return False
        if status == _k.NOT_FINITE:
            raise np.linalg.LinAlgError("covariance is not finite")
        if status == _k.NOT_PD:
            P, _ = repair_covariance(P)
            self.repairs += 1
        self.x, self.P = x, P
        return True
