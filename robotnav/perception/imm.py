"""Interacting multiple model (IMM) filtering of obstacle tracks, batched over tracks.

State ``[x, y, vx, vy]`` (map frame), four motion models:

* ``CV``: constant velocity, white acceleration of ``cv_accel_std`` (people walking steadily);
* ``MANEUVER``: the velocity jumps by about ``maneuver_std`` per axis at a uniform moment of the
  interval (stops, starts, turns);
* ``REVERSAL``: the velocity turns round at a uniform moment ``tau`` of the interval ``dt``: it is
  ``-v`` after it, and the position ``p + (2 tau - dt) v``, whose mean is ``p`` and whose spread
  along ``v`` is ``dt^2 / 3 (v v^T + P_vv)`` (people pacing a corridor turn round on the spot; the
  maneuver model can explain that too, but only the reversal model knows the new velocity from
  the first scans after it);
* ``REVERSED``: constant velocity again, right after a reversal. A reversal late in an interval
  cannot be told from none by that interval's scan (it moved the walker little), only by the next
  ones; so the reversal's hypothesis lives on as this model, filtered on its own, for as long as
  the scans leave it likely (``reversed_stay``), instead of being mixed back into ``CV`` at once:
  mixed back, its velocity (the opposite of CV's) would spread CV's covariance by
  ``p_reversal (2 v)^2`` at every scan, and hedge every track's velocity toward zero.

The models switch as a Markov chain (``transition``, rows from, columns to: ``CV`` goes to
``MANEUVER`` or ``REVERSAL``, ``REVERSAL`` always to ``REVERSED``, which returns to ``CV``). One step is the
standard IMM cycle (Blom & Bar-Shalom; filterpy's ``IMMEstimator`` does the same for one track):
mix the models' estimates by the mixing probabilities, predict each with its model, update each
with the measurement, weigh the models by their likelihoods. Every function takes ``T`` tracks
at once: ``x`` (T, M, 4), ``P`` (T, M, 4, 4), ``mu`` (T, M); a measurement is
``z = H x`` with ``H`` (T, 2, 4) (a cluster measured ``dt`` before the track's time has
``H = [I, dt I]``) and noise ``R`` (T, 2, 2).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

CV, MANEUVER, REVERSAL, REVERSED = 0, 1, 2, 3
N_MODELS = 4
_LOG_2PI = math.log(2.0 * math.pi)


@dataclasses.dataclass(frozen=True)
class ImmModels:
    cv_accel_std: float          # m/s^2, white acceleration of the constant-velocity model
    maneuver_accel_std: float    # m/s^2, the same under the maneuver model ...
    maneuver_std: float          # m/s per axis, ... plus a velocity jump of about this much
    reversal_speed_std: float    # m/s per axis: the speed after a reversal is the speed before, about
    transition: np.ndarray       # (M, M) Markov switching probabilities per update, rows sum to 1

    @staticmethod
    def make(cv_accel_std: float, maneuver_accel_std: float, maneuver_std: float,
             reversal_speed_std: float, p_maneuver: float, p_reversal: float,
             maneuver_stay: float, reversed_stay: float = 0.5) -> ImmModels:
        tm = np.array([[1.0 - p_maneuver - p_reversal, p_maneuver, p_reversal, 0.0],
                       [1.0 - maneuver_stay, maneuver_stay, 0.0, 0.0],
                       [0.0, 0.0, 0.0, 1.0],
                       [1.0 - reversed_stay, 0.0, 0.0, reversed_stay]])
        return ImmModels(cv_accel_std, maneuver_accel_std, maneuver_std, reversal_speed_std, tm)

    @property
    def initial_mu(self) -> np.ndarray:
        """Model probabilities of a new track: those after a step from CV."""
        return self.transition[CV].copy()


def white_q(dt: np.ndarray, std: float) -> np.ndarray:
    """(T, 4, 4) discrete white-acceleration noise (filterpy's ``Q_discrete_white_noise`` of order
    2, both axes, state order x, y, vx, vy)."""
    dt = np.asarray(dt, dtype=float)
    v = std * std
    Q = np.zeros(dt.shape + (4, 4))
    Q[..., 0, 0] = Q[..., 1, 1] = v * dt ** 4 / 4.0
    Q[..., 0, 2] = Q[..., 2, 0] = Q[..., 1, 3] = Q[..., 3, 1] = v * dt ** 3 / 2.0
    Q[..., 2, 2] = Q[..., 3, 3] = v * dt * dt
    return Q


def jump_q(dt: np.ndarray, std: float) -> np.ndarray:
    """(T, 4, 4) covariance of a velocity jump of ``std`` per axis at a uniform moment in ``dt``."""
    dt = np.asarray(dt, dtype=float)
    v = std * std
    Q = np.zeros(dt.shape + (4, 4))
    Q[..., 0, 0] = Q[..., 1, 1] = v * dt * dt / 3.0
    Q[..., 0, 2] = Q[..., 2, 0] = Q[..., 1, 3] = Q[..., 3, 1] = v * dt / 2.0
    Q[..., 2, 2] = Q[..., 3, 3] = v
    return Q


def transitions(dt: np.ndarray) -> np.ndarray:
    """(T, M, 4, 4) state transitions of the models over ``dt`` (T,)."""
    dt = np.asarray(dt, dtype=float)
    F = np.zeros(dt.shape + (N_MODELS, 4, 4))
    F[..., :, 0, 0] = F[..., :, 1, 1] = 1.0
    for m in (CV, MANEUVER, REVERSED):
        F[..., m, 0, 2] = F[..., m, 1, 3] = dt
        F[..., m, 2, 2] = F[..., m, 3, 3] = 1.0
    F[..., REVERSAL, 2, 2] = F[..., REVERSAL, 3, 3] = -1.0  # the position's mean stays
    return F


def process_noise(models: ImmModels, dt: np.ndarray, x0: np.ndarray, P0: np.ndarray) -> np.ndarray:
    """(T, M, 4, 4) process noise of the models, given the mixed estimates they start from
    (the reversal's spread along the line of motion depends on the speed)."""
    dt = np.asarray(dt, dtype=float)
    Q = np.empty(dt.shape + (N_MODELS, 4, 4))
    Q[..., CV, :, :] = Q[..., REVERSED, :, :] = white_q(dt, models.cv_accel_std)
    Q[..., MANEUVER, :, :] = white_q(dt, models.maneuver_accel_std) + jump_q(dt, models.maneuver_std)
    v = x0[..., REVERSAL, 2:]                                              # (T, 2)
    spread = (dt * dt / 3.0)[..., None, None] * (v[..., :, None] * v[..., None, :]
                                                 + P0[..., REVERSAL, 2:, 2:])
    Qr = white_q(dt, models.cv_accel_std)
    Qr[..., :2, :2] += spread
    Qr[..., 2, 2] += models.reversal_speed_std ** 2
    Qr[..., 3, 3] += models.reversal_speed_std ** 2
    Q[..., REVERSAL, :, :] = Qr
    return Q


def mix(x: np.ndarray, P: np.ndarray, mu: np.ndarray, transition: np.ndarray
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The IMM's interaction step: the mixed estimate each model starts from, and the predicted
    model probabilities ``cbar`` (T, M)."""
    cbar = mu @ transition                                                 # (T, M)
    w = mu[:, :, None] * transition[None, :, :] / np.maximum(cbar[:, None, :], 1e-300)  # (T, i, j)
    x0 = np.einsum("tij,tia->tja", w, x)
    d = x[:, :, None, :] - x0[:, None, :, :]                               # (T, i, j, 4)
    P0 = np.einsum("tij,tiab->tjab", w, P) + np.einsum("tij,tija,tijb->tjab", w, d, d)
    return x0, P0, cbar


def predict(models: ImmModels, x: np.ndarray, P: np.ndarray, mu: np.ndarray, dt: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mix, then predict every model over ``dt`` (T,): the predicted ``x``, ``P`` and ``cbar``
    (the model probabilities before the measurement)."""
    x0, P0, cbar = mix(x, P, mu, models.transition)
    F = transitions(dt)
    Q = process_noise(models, dt, x0, P0)
    xp = np.einsum("tmij,tmj->tmi", F, x0)
    Pp = np.einsum("tmij,tmjk,tmlk->tmil", F, P0, F) + Q
    return xp, Pp, cbar


def update(x: np.ndarray, P: np.ndarray, cbar: np.ndarray, z: np.ndarray, H: np.ndarray,
           R: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Update every model with ``z`` (T, 2); the updated ``x``, ``P``, the model probabilities
    ``mu`` and the models' log-likelihoods (T, M). The covariance update is Joseph's form, as
    filterpy's."""
    Hm = H[:, None, :, :]                                                  # (T, 1, 2, 4)
    y = z[:, None, :] - np.einsum("tmij,tmj->tmi", np.broadcast_to(Hm, x.shape[:2] + (2, 4)), x)
    PHt = np.einsum("tmij,tmkj->tmik", P, np.broadcast_to(Hm, x.shape[:2] + (2, 4)))  # (T, M, 4, 2)
    S = np.einsum("tmij,tmjk->tmik", np.broadcast_to(Hm, x.shape[:2] + (2, 4)), PHt) + R[:, None]
    a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
    det = a * d - b * c
    Si = np.stack([np.stack([d, -b], -1), np.stack([-c, a], -1)], -2) / det[..., None, None]
    K = np.einsum("tmij,tmjk->tmik", PHt, Si)                              # (T, M, 4, 2)
    xu = x + np.einsum("tmij,tmj->tmi", K, y)
    I_KH = np.eye(4) - np.einsum("tmij,tjk->tmik", K, H)
    Pu = (np.einsum("tmij,tmjk,tmlk->tmil", I_KH, P, I_KH)
          + np.einsum("tmij,tjk,tmlk->tmil", K, R, K))
    ll = -0.5 * np.einsum("tmi,tmij,tmj->tm", y, Si, y) - 0.5 * np.log(det) - _LOG_2PI
    lw = ll + np.log(np.maximum(cbar, 1e-300))
    lw -= lw.max(axis=1, keepdims=True)
    w = np.exp(lw)
    mu = w / w.sum(axis=1, keepdims=True)
    return xu, Pu, mu, ll


def combine(x: np.ndarray, P: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mixture's mean (T, 4) and covariance (T, 4, 4)."""
    xc = np.einsum("tm,tma->ta", mu, x)
    d = x - xc[:, None, :]
    Pc = np.einsum("tm,tmab->tab", mu, P) + np.einsum("tm,tma,tmb->tab", mu, d, d)
    return xc, Pc
