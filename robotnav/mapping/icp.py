"""Point-to-line ICP: a scan's endpoints aligned to another set of endpoints, free of the grid.

A likelihood field on 5 cm cells has local optima a cell apart where walls are rasterised from
noisy returns; the loop closure's edge is refined here against the raw endpoints of the submap's
keyframes instead. Each iteration pairs every point with its nearest map point (a KD-tree,
within ``max_pair_m``), takes that map point's line from the principal axis of its ``k_normal``
nearest map neighbours, and solves the linearised point-to-line least squares (3 x 3) for the pose
increment. Vectorised throughout: the KD-tree answers all points at once.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from robotnav.core.types import Pose2D


class PointSet:
    """Map-frame points with a unit normal each (from their local principal axis)."""

    def __init__(self, points: np.ndarray, k_normal: int = 40) -> None:
        self.points = np.asarray(points, dtype=float).reshape(-1, 2)
        self.tree = cKDTree(self.points)
        k = min(k_normal, len(self.points))
        _, nb = self.tree.query(self.points, k=k)
        nb = np.asarray(nb).reshape(len(self.points), -1)
        q = self.points[nb] - self.points[nb].mean(axis=1, keepdims=True)     # (N, k, 2)
        sxx, syy, sxy = (q[..., 0] ** 2).sum(1), (q[..., 1] ** 2).sum(1), (q[..., 0] * q[..., 1]).sum(1)
        ang = 0.5 * np.arctan2(2.0 * sxy, sxx - syy) + 0.5 * math.pi       # across the principal axis
        self.normals = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        # how line-like the neighbourhood is: 0 for a blob, 1 for a line
        tr = sxx + syy
        disc = np.sqrt((sxx - syy) ** 2 + 4.0 * sxy * sxy)
        self.linear = np.where(tr > 0.0, disc / np.maximum(tr, 1e-12), 0.0)


def align(points_base: np.ndarray, target: PointSet, prior: Pose2D, *, max_pair_m: float = 0.1,
          iterations: int = 20, min_pairs: int = 30, min_linear: float = 0.7,
          min_information: float = 20.0) -> tuple[Pose2D, int]:
    """The pose putting ``points_base`` on ``target``'s lines, from ``prior``; and the number of
    pairs used in the last iteration. 0 (and the prior) when too few points pair, or when the
    lines leave a direction unpinned (the smallest eigenvalue of J^T J, about the number of
    points pinning the weakest direction, below ``min_information``: a corridor)."""
    pts = np.asarray(points_base, dtype=float).reshape(-1, 2)
    x, y, th = prior.x, prior.y, prior.yaw
    used = 0
    for _ in range(iterations):
        c, s = math.cos(th), math.sin(th)
        qx = c * pts[:, 0] - s * pts[:, 1] + x
        qy = s * pts[:, 0] + c * pts[:, 1] + y
        d, idx = target.tree.query(np.stack([qx, qy], axis=1), distance_upper_bound=max_pair_m)
        ok = np.isfinite(d)
        ok[ok] = target.linear[idx[ok]] >= min_linear
        used = int(ok.sum())
        if used < min_pairs:
            return prior, 0
        n = target.normals[idx[ok]]
        b = target.points[idx[ok]]
        px, py = qx[ok], qy[ok]
        r = n[:, 0] * (px - b[:, 0]) + n[:, 1] * (py - b[:, 1])
        # d(q)/d(theta) about the pose's position: (-(qy - y), qx - x)
        J = np.stack([n[:, 0], n[:, 1], n[:, 0] * -(py - y) + n[:, 1] * (px - x)], axis=1)
        H = J.T @ J
        if float(np.linalg.eigvalsh(H)[0]) < min_information:
            return prior, 0
        step = -np.linalg.solve(H, J.T @ r)
        x, y, th = x + step[0], y + step[1], th + step[2]
        if math.hypot(step[0], step[1]) < 1e-5 and abs(step[2]) < 1e-6:
            break
    return Pose2D(float(x), float(y), math.remainder(th, 2 * math.pi)), used
