"""IMU calibration from samples: gyro bias, accelerometer offsets, magnetometer hard/soft iron.

What a ground robot can observe (it only stands level and yaws):

* **Gyro bias**, all three axes: the mean rate while standing still.
* **Accelerometer**: standing level at several headings ``psi_k`` the horizontal reading is
  ``a_xy = b_xy + R(-psi_k) t`` with ``t`` the floor's tilt (gravity's horizontal part, fixed in
  the world): two or more headings separate the sensor offset ``b_xy`` from the floor. On z only
  ``scale_z * g + b_z`` is seen: ``b_z`` is given for a scale of 1, and no scale is observable
  (that needs the sensor on its sides).
* **Magnetometer**, rotating about z: the readings trace a planar ellipse,
  ``raw = c + A u(yaw)`` with ``A`` the first two columns of the distortion times the horizontal
  field. Its centre's x, y are the hard iron (the vertical field's share through the distortion's
  third column aside, zero for a level chip), its shape the horizontal 2 x 2 block of the soft
  iron up to a rotation and a scale (north and the field strength are unknown). The hard iron's z
  and the soft iron's third row and column need tilting the sensor: not observable here.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robotnav.calibration.errors import CalibrationFailed

GRAVITY_MPS2 = 9.80665


@dataclasses.dataclass(frozen=True)
class Estimate:
    value: np.ndarray
    std: np.ndarray


def gyro_bias(gyro: np.ndarray, block: int = 50) -> Estimate:
    """Mean rate of still samples (N, 3); the std from the spread of block means (``block``
    samples each, so correlated noise is not understated)."""
    g = np.asarray(gyro, dtype=float).reshape(-1, 3)
    if len(g) < 2 * block:
        raise CalibrationFailed(f"gyro bias: {len(g)} still samples, at least {2 * block} needed")
    n = len(g) // block
    means = g[: n * block].reshape(n, block, 3).mean(axis=1)
    std = means.std(axis=0, ddof=1) / math.sqrt(n)
    return Estimate(g.mean(axis=0), std)


def accel_offsets(means: np.ndarray, headings_rad: np.ndarray, stds: np.ndarray) -> tuple[Estimate, np.ndarray]:
    """Offsets (b_x, b_y, b_z) from still, level poses: per pose the mean reading (K, 3), its
    heading (K,) and the std of that mean (K, 3). Returns the estimate and the floor tilt (t_x, t_y)
    in m/s^2 (world frame). Needs two headings at least 30 degrees apart."""
    a = np.asarray(means, dtype=float).reshape(-1, 3)
    psi = np.asarray(headings_rad, dtype=float)
    s = np.asarray(stds, dtype=float).reshape(-1, 3)
    spread = np.abs(np.angle(np.exp(1j * (psi[:, None] - psi[None, :]))))
    if len(a) < 2 or spread.max() < math.radians(30):
        raise CalibrationFailed("accelerometer: still poses at two or more headings (30 degrees apart) needed")
    rows, rhs, w = [], [], []
    for k in range(len(a)):
        c, sn = math.cos(psi[k]), math.sin(psi[k])
        # R(-psi) t = (c t_x + s t_y, -s t_x + c t_y)
        rows.append([1.0, 0.0, c, sn])
        rows.append([0.0, 1.0, -sn, c])
        rhs += [a[k, 0], a[k, 1]]
        w += [1.0 / max(s[k, 0], 1e-6), 1.0 / max(s[k, 1], 1e-6)]
    J, r, W = np.array(rows), np.array(rhs), np.array(w)
    sol, *_ = np.linalg.lstsq(J * W[:, None], r * W, rcond=None)
    cov = np.linalg.inv((J * W[:, None]).T @ (J * W[:, None]))
    res = r - J @ sol
    dof = max(len(r) - 4, 1)
    s2 = max(float(np.sum((res * W) ** 2)) / dof, 1.0)  # the spread, if it exceeds the stated noise
    std_xy = np.sqrt(np.diag(cov)[:2] * s2)
    bz = float(np.mean(a[:, 2]) - GRAVITY_MPS2)
    std_z = float(np.sqrt(np.sum(s[:, 2] ** 2)) / len(a))
    return Estimate(np.array([sol[0], sol[1], bz]), np.array([std_xy[0], std_xy[1], std_z])), sol[2:]


@dataclasses.dataclass(frozen=True)
class MagFit:
    hard_iron_xy: np.ndarray       # (2,) T: the ellipse's centre
    hard_iron_xy_std: np.ndarray   # (2,)
    soft_iron_xy: np.ndarray       # (2, 2): the correction, determinant 1 (keeps the field strength)
    soft_iron_xy_std: np.ndarray   # (2, 2)
    radius_T: float                # the corrected horizontal field
    z_mean_T: float                # the mean vertical reading (hard iron z + vertical field, not separable)
    z_spread_T: float              # its std along the ellipse: large means a tilted chip
    residual_rms: float            # of the corrected radius, relative
    turn_rad: float                # the yaw covered by the samples


def _ellipse(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Centre (2,), correction W (2, 2, det 1) and radius of an ellipse through points (N, 2), by
    the algebraic least-squares conic ``a x^2 + b xy + c y^2 + d x + e y = 1`` (points centred and
    scaled first, for conditioning)."""
    m = xy.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((xy - m) ** 2, axis=1))))
    if not scale > 0:
        raise CalibrationFailed("magnetometer: the readings do not change (no rotation, or a dead sensor)")
    p = (xy - m) / scale
    x, y = p[:, 0], p[:, 1]
    D = np.stack([x * x, x * y, y * y, x, y], axis=1)
    coef, *_ = np.linalg.lstsq(D, np.ones(len(p)), rcond=None)
    a, b, c, d, e = coef
    M = np.array([[a, b / 2], [b / 2, c]])
    ev = np.linalg.eigvalsh(M)
    if not (np.all(np.isfinite(ev)) and ev[0] > 0):
        raise CalibrationFailed("magnetometer: the readings do not lie on an ellipse (the fit did not converge)")
    centre = np.linalg.solve(2 * M, -np.array([d, e]))
    k = 1.0 + centre @ M @ centre  # (p - centre)^T M (p - centre) = k
    Mn = M / k
    w, V = np.linalg.eigh(Mn)
    root = V @ np.diag(np.sqrt(w)) @ V.T  # maps the ellipse to the unit circle
    det = float(np.linalg.det(root))
    W = root / math.sqrt(det)            # determinant 1
    radius = 1.0 / math.sqrt(det)        # the geometric mean of the semi-axes
    return m + scale * centre, W, radius * scale


def magnetometer(raw_T: np.ndarray, yaw_rad: np.ndarray, subsets: int = 8) -> MagFit:
    """Ellipse fit of raw readings (N, 3) taken while rotating about z, ``yaw_rad`` (N,) the yaw
    (unwrapped, for the coverage check). Needs at least 300 degrees of turn. The std comes from the
    spread of fits to ``subsets`` interleaved subsets of the samples."""
    m = np.asarray(raw_T, dtype=float).reshape(-1, 3)
    yaw = np.asarray(yaw_rad, dtype=float)
    ok = np.all(np.isfinite(m), axis=1)
    m, yaw = m[ok], yaw[ok]
    turn = float(np.ptp(yaw)) if len(yaw) else 0.0
    if len(m) < 20 * subsets:
        raise CalibrationFailed(f"magnetometer: {len(m)} samples while rotating, at least {20 * subsets} needed")
    if turn < math.radians(300):
        raise CalibrationFailed(f"magnetometer: the robot turned {math.degrees(turn):.0f} degrees, 300 needed")
    centre, W, radius = _ellipse(m[:, :2])
    corrected = (m[:, :2] - centre) @ W.T
    rr = np.linalg.norm(corrected, axis=1)
    resid = float(np.sqrt(np.mean((rr / radius - 1.0) ** 2)))
    if resid > 0.1:
        raise CalibrationFailed(f"magnetometer: the readings are {resid:.0%} off an ellipse (disturbed field?)")
    cs, Ws = [], []
    for i in range(subsets):
        c_i, W_i, _ = _ellipse(m[i::subsets, :2])
        cs.append(c_i)
        Ws.append(W_i)
    c_std = np.std(cs, axis=0, ddof=1) / math.sqrt(subsets)
    W_std = np.std(Ws, axis=0, ddof=1) / math.sqrt(subsets)
    return MagFit(centre, c_std, W, W_std, radius, float(m[:, 2].mean()), float(m[:, 2].std()), resid, turn)
