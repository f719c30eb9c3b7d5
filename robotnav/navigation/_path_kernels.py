"""Arc-length lookups along a dense path, compiled (numba, ``cache=True``).

:func:`project` is :meth:`robotnav.navigation.local_goal.LocalGoalSelector`'s closest-point
projection (twice a cycle, over every segment of the path: a dozen numpy calls on a few hundred
segments), segment by segment with the numpy version's operations in its order, so its answer is
the numpy one's exactly.

:meth:`robotnav.navigation.local_goal.LocalGoalSelector.points_at` runs several times a cycle
(the passing policy's room probes, the path-blocked check) on a dozen arc lengths: in numpy that
is ten array calls (two ``np.clip``, a ``searchsorted``, fancy indexing) whose overhead is the
whole cost. :func:`points_at` does the same operations in the same order, point by point, so its
result is the numpy one's exactly.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.compiled import kernel


@kernel
def points_at(points, cum, seg_len, s):
    """For every arc length in ``s``: the path point there (the path has >= 2 points)."""
    n = s.shape[0]
    out = np.empty((n, 2))
    last = cum[cum.shape[0] - 1]
    imax = points.shape[0] - 2
    for k in range(n):
        sk = min(max(s[k], 0.0), last)
        i = np.searchsorted(cum, sk, side="right") - 1
        i = min(max(i, 0), imax)
        t = (sk - cum[i]) / max(seg_len[i], 1e-12)
        t = min(max(t, 0.0), 1.0)
        out[k, 0] = points[i, 0] + (points[i + 1, 0] - points[i, 0]) * t
        out[k, 1] = points[i, 1] + (points[i + 1, 1] - points[i, 1]) * t
    return out


@kernel
def project(points, cum, seg_len, x, y, s_min):
    """(arc length, distance) of the point of the path (>= 2 points) closest to (x, y) among the
    segment points at arc length >= ``s_min`` (the first such minimum; (arc length of the first
    segment's projection, inf) when there is none)."""
    best_i = 0
    best_d = math.inf
    best_s = 0.0
    for i in range(points.shape[0] - 1):
        ax = points[i, 0]
        ay = points[i, 1]
        dx = points[i + 1, 0] - ax
        dy = points[i + 1, 1] - ay
        L2 = max(seg_len[i] * seg_len[i], 1e-12)
        t = ((x - ax) * dx + (y - ay) * dy) / L2
        t = min(max(t, 0.0), 1.0)
        s = cum[i] + t * seg_len[i]
        d = math.hypot(ax + dx * t - x, ay + dy * t - y) if s >= s_min else math.inf
        if i == 0:
            best_s = s
            best_d = d
        elif d < best_d:
            best_i, best_d, best_s = i, d, s
    return best_s, best_d, best_i


@kernel
def key_point_arcs(points, cum, kps):
    """Arc length ``cum[i]`` of the path point ``points[i]`` nearest each key point (the first
    nearest, as ``np.argmin`` of ``np.hypot`` picks it)."""
    n, m = points.shape[0], kps.shape[0]
    out = np.empty(m)
    for j in range(m):
        best, bd = -1, 0.0
        for i in range(n):
            d = np.hypot(points[i, 0] - kps[j, 0], points[i, 1] - kps[j, 1])
            if best < 0 or d < bd or (d != d and bd == bd):
                best, bd = i, d
        out[j] = cum[best]
    return out


def warm_up() -> None:
    """Compile (or load from the cache) before the first control cycle needs it."""
    pts = np.zeros((2, 2))
    pts.setflags(write=False)  # a Path's points are read-only
    points_at(pts, np.array([0.0, 1.0]), np.array([1.0]), np.zeros(1))
    project(pts, np.array([0.0, 1.0]), np.array([1.0]), 0.5, 0.5, 0.0)
    key_point_arcs(pts, np.array([0.0, 1.0]), np.zeros((2, 2)))
