"""A 2-D pose graph over keyframes, optimised with scipy's sparse least squares.

Nodes are poses (x, y, yaw) in the map frame; node 0 is held fixed (it defines the frame). An
edge (i, j, z, std) says "node j seen from node i is at z = (dx, dy, dyaw)" (i's frame); its
residual is ``(T_i^-1 T_j - z) / std`` with the angle wrapped. A Huber loss limits what a wrong
loop closure can pull. The Jacobian's sparsity (each residual depends on two nodes) is passed to
``least_squares``, so the cost grows with the number of edges, not its square.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix


@dataclasses.dataclass(frozen=True)
class Edge:
    i: int
    j: int
    z: tuple[float, float, float]
    std: tuple[float, float, float]
    loop: bool = False


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Poses ``b`` (N, 3) seen from poses ``a`` (N, 3)."""
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, _wrap(b[:, 2] - a[:, 2])], axis=1)


def _wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def optimize(poses: np.ndarray, edges: list[Edge], huber_scale: float = 3.0,
             max_nfev: int = 50) -> np.ndarray:
    """Optimised poses (N, 3); node 0 fixed. Returns the input if there is nothing to solve."""
    poses = np.asarray(poses, dtype=float)
    n = len(poses)
    if n < 2 or not edges:
        return poses.copy()
    ii = np.array([e.i for e in edges])
    jj = np.array([e.j for e in edges])
    z = np.array([e.z for e in edges], dtype=float)
    w = 1.0 / np.array([e.std for e in edges], dtype=float)
    anchor = poses[0]

    def full(x: np.ndarray) -> np.ndarray:
        return np.vstack([anchor, x.reshape(-1, 3)])

    def fun(x: np.ndarray) -> np.ndarray:
        p = full(x)
        r = relative(p[ii], p[jj]) - z
        r[:, 2] = _wrap(r[:, 2])
        return (r * w).ravel()

    m = len(edges)
    rows, cols = [], []
    for nodes in (ii, jj):                      # the 3x3 blocks of each edge's two nodes
        keep = nodes > 0
        k = np.flatnonzero(keep)
        r = (3 * k[:, None, None] + np.arange(3)[None, :, None]).repeat(3, axis=2)
        c = (3 * (nodes[keep] - 1)[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1)
        rows.append(r.ravel())
        cols.append(c.ravel())
    sparsity = coo_matrix((np.ones(sum(len(r) for r in rows), dtype=np.int8),
                           (np.concatenate(rows), np.concatenate(cols))), shape=(3 * m, 3 * (n - 1)))
    res = least_squares(fun, poses[1:].ravel(), jac_sparsity=sparsity.tocsr(), method="trf",
                        loss="huber", f_scale=huber_scale, max_nfev=max_nfev, x_scale="jac")
    out = full(res.x)
    out[:, 2] = _wrap(out[:, 2])
    return out
