"""Cubic Bézier corner smoothing of a key-point polyline (paper eq. 5), never colliding.

At every interior key point K with incoming direction u_in and outgoing u_out the corner is cut
by a cubic Bézier B(t) = (1-t)^3 P0 + 3t(1-t)^2 P1 + 3t^2(1-t) P2 + t^3 P3 with

    P0 = K - d u_in,  P1 = K - (1 - h) d u_in,  P2 = K + (1 - h) d u_out,  P3 = K + d u_out,

so the curve leaves the straight segments with their own tangent (continuous tangents at the
joints). ``d`` is at most half of each adjacent segment (curves never overlap) and at most
``max_cut_m``; ``h`` is the handle ratio. Every curve is sampled at the output spacing and every
chord of the samples is checked on the inflated map. A colliding curve is tightened (d halved,
up to three times) and otherwise its corner is kept; the straight parts lie on the key-point
segments, which are free, so the output never collides.
"""

from __future__ import annotations

import numpy as np

from robotnav.planning import _kernels as K
from robotnav.planning.prepared import PlanningGrid

HALVINGS = 3


def _corner_curves(kp: np.ndarray, d: np.ndarray, h: float, spacing: float):
    """Samples of the corner curves at kp[1:-1] with cut lengths d: (points (M, 2), starts)."""
    k = kp[1:-1]
    u_in = kp[1:-1] - kp[:-2]
    u_in /= np.hypot(u_in[:, 0], u_in[:, 1])[:, None]
    u_out = kp[2:] - kp[1:-1]
    u_out /= np.hypot(u_out[:, 0], u_out[:, 1])[:, None]
    p0 = k - d[:, None] * u_in
    p1 = k - ((1 - h) * d)[:, None] * u_in
    p2 = k + ((1 - h) * d)[:, None] * u_out
    p3 = k + d[:, None] * u_out
    poly = (np.hypot(*(p1 - p0).T) + np.hypot(*(p2 - p1).T) + np.hypot(*(p3 - p2).T))
    counts = np.where(d > 0, np.maximum(3, np.ceil(poly / spacing).astype(np.int64) + 1), 1)
    starts = np.concatenate([[0], np.cumsum(counts)])
    seg = np.repeat(np.arange(len(counts)), counts)
    local = np.arange(starts[-1]) - starts[seg]
    s = local / np.maximum(counts[seg] - 1, 1)
    a, b = (1 - s) ** 3, 3 * s * (1 - s) ** 2
    c, e = 3 * s * s * (1 - s), s ** 3
    pts = (a[:, None] * p0[seg] + b[:, None] * p1[seg] + c[:, None] * p2[seg] + e[:, None] * p3[seg])
    return pts, starts


def densify(kp: np.ndarray, spacing: float) -> np.ndarray:
    """The polyline through ``kp`` with consecutive points at most ``spacing`` apart."""
    kp = np.asarray(kp, dtype=float)
    if len(kp) < 2:
        return kp
    dd = np.diff(kp, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(dd[:, 0], dd[:, 1]) / spacing).astype(np.int64))
    seg = np.repeat(np.arange(len(dd)), n)
    t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / n[seg]
    return np.vstack([kp[seg] + t[:, None] * dd[seg], kp[-1:]])


def smooth(kp_cells: np.ndarray, pg: PlanningGrid, handle_ratio: float, max_cut_m: float,
           spacing_m: float) -> tuple[np.ndarray, int]:
    """Dense smoothed path (cell coordinates) along the key points, and the corners kept sharp."""
    kp = np.asarray(kp_cells, dtype=float)
    spacing = spacing_m / pg.resolution
    if len(kp) < 3:
        return densify(kp, spacing), 0
    seg_len = np.hypot(*np.diff(kp, axis=0).T)
    d = np.minimum(np.minimum(seg_len[:-1], seg_len[1:]) / 2.0, max_cut_m / pg.resolution)
    for it in range(HALVINGS + 1):
        pts, starts = _corner_curves(kp, d, handle_ratio, spacing)
        ok = K.polylines_free(np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1]),
                              starts, pg.padded, pg.thr_c, pg.delta_c)
        bad = ~ok & (d > 0)
        if not bad.any():
            break
        d[bad] = d[bad] * 0.5 if it < HALVINGS else 0.0
    if bad.any():
        pts, starts = _corner_curves(kp, d, handle_ratio, spacing)
    full = np.vstack([kp[:1], pts, kp[-1:]])
    keep = np.ones(len(full), dtype=bool)
    keep[1:] = np.hypot(*np.diff(full, axis=0).T) > 1e-9
    return densify(full[keep], spacing), int(np.count_nonzero(d == 0))
