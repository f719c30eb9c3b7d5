"""The lidar's mount (x, y, yaw in base_link) from scan matching with the believed mount.

If the lidar really sits at ``m`` but the stack believes ``m_b``, matching a scan against the map
gives not the base pose ``p`` but ``p' = p . E`` with the error ``E = m . m_b^-1`` fixed in the
base frame. So:

* **yaw**: during a straight run along the base's x axis (forward or back) the matched position
  moves along the true heading, while the matched yaw is that heading plus ``E.yaw``:
  ``E.yaw = yaw' - atan2(dy', dx')`` (``+ pi`` for a backward run);
* **offset**: rotating in place about the true centre ``c``, the matched position is
  ``c + R(yaw' - E.yaw) E.t``, a circle of radius ``|E.t|``: linear least squares in ``c`` and
  ``E.t`` over the stops of the rotation;
* the mount is then ``m = E . m_b``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robotnav.calibration.errors import CalibrationFailed
from robotnav.core.types import Pose2D


@dataclasses.dataclass(frozen=True)
class MountEstimate:
    mount: Pose2D
    x_std_m: float
    y_std_m: float
    yaw_std_rad: float
    error: Pose2D            # E: the believed mount's error in the base frame
    centre_xy: tuple[float, float]


def yaw_error(legs: list[tuple[np.ndarray, np.ndarray, int]], pos_std_m: float,
              yaw_std_rad: float) -> tuple[float, float]:
    """``E.yaw`` from straight legs: (start pose, end pose, +1 forward / -1 backward) in the map."""
    vals, stds = [], []
    for a, b, sign in legs:
        dx, dy = b[0] - a[0], b[1] - a[1]
        d = math.hypot(dx, dy)
        if d < 0.1:
            raise CalibrationFailed(f"lidar mount: a straight leg of {d:.3f} m (0.1 m needed)")
        heading = math.atan2(dy, dx) + (0.0 if sign > 0 else math.pi)
        mean_yaw = a[2] + 0.5 * math.remainder(b[2] - a[2], 2 * math.pi)
        vals.append(math.remainder(mean_yaw - heading, 2 * math.pi))
        stds.append(math.hypot(math.sqrt(2.0) * pos_std_m / d, yaw_std_rad / math.sqrt(2.0)))
    v = np.array(vals)
    mean = float(np.angle(np.mean(np.exp(1j * v))))
    prop = float(1.0 / math.sqrt(np.sum(1.0 / np.array(stds) ** 2)))
    spread = float(np.std(np.remainder(v - mean + math.pi, 2 * math.pi) - math.pi, ddof=1) / math.sqrt(len(v))) if len(v) > 1 else 0.0
    return mean, max(prop, spread)


def offset_error(stops: np.ndarray, e_yaw: float, pos_std_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``E.t`` (2,), its std (2,) and the rotation centre (2,) from matched poses (K, 3) at rest
    during a rotation in place."""
    s = np.asarray(stops, dtype=float).reshape(-1, 3)
    th = s[:, 2] - e_yaw
    spread = float(np.abs(np.angle(np.exp(1j * (th[:, None] - th[None, :])))).max()) if len(s) else 0.0
    if len(s) < 3 or spread < math.radians(90):
        raise CalibrationFailed("lidar mount: stops at three or more headings spanning 90 degrees needed")
    c, sn = np.cos(th), np.sin(th)
    J = np.zeros((2 * len(s), 4))
    J[0::2, 0] = 1.0
    J[1::2, 1] = 1.0
    J[0::2, 2], J[0::2, 3] = c, -sn
    J[1::2, 2], J[1::2, 3] = sn, c
    r = s[:, :2].ravel()
    sol, *_ = np.linalg.lstsq(J, r, rcond=None)
    res = r - J @ sol
    dof = max(len(r) - 4, 1)
    s2 = max(float(res @ res) / dof, pos_std_m ** 2)
    cov = s2 * np.linalg.inv(J.T @ J)
    return sol[2:], np.sqrt(np.diag(cov)[2:]), sol[:2]


def estimate(legs: list[tuple[np.ndarray, np.ndarray, int]], stops: np.ndarray, believed: Pose2D,
             pos_std_m: float, yaw_std_rad: float) -> MountEstimate:
    e_yaw, e_yaw_std = yaw_error(legs, pos_std_m, yaw_std_rad)
    et, et_std, centre = offset_error(stops, e_yaw, pos_std_m)
    E = Pose2D(float(et[0]), float(et[1]), e_yaw)
    mount = E.compose(believed)
    # the std of E.t carries into the mount through E's rotation (believed offsets are small)
    return MountEstimate(mount, float(et_std[0]), float(et_std[1]), e_yaw_std, E,
                         (float(centre[0]), float(centre[1])))
