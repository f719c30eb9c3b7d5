"""The DWA's per-cycle inner loops, compiled with numba (``cache=True``: compiled once per machine,
``robotnav warmup``).

The rollouts stay numpy (:func:`robotnav.control.rollout.rollout_xy`: a few SIMD passes, float32
sin and cos that a scalar loop would not reproduce bit for bit). One kernel replaces the few dozen
numpy passes over (T, K) and (T, M, K) arrays that follow:

* :func:`evaluate`: per candidate, in one pass over its time steps, the bilinear clearance lookup
  of :class:`robotnav.control.clearance.ClearanceWindow`, its minimum, the first step at or
  below the collision threshold, the end clearance, the minimum over the stob path, and the
  smallest gap to the predicted dynamic obstacles (:func:`robotnav.control.critics.dynamic_gap`).

It does the arithmetic of the numpy code in the same precision and order (float32 where it uses
float32; no fastmath, so no reassociation or fused multiply-adds), so the controller picks the
same command either way; ``DWAController(..., fused=False)`` runs the numpy reference, and a test
compares the two on randomised scenes.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.compiled import kernel


@kernel
def _lookup(coef, nx, x0, y0, inv, x, y):
    tx = (x - x0) * inv
    ty = (y - y0) * inv
    gx = np.float32(math.floor(tx))
    gy = np.float32(math.floor(ty))
    tx = tx - gx
    ty = ty - gy
    i = int(gy) * nx + int(gx)
    n = coef.shape[0]
    if i < 0:
        i = 0
    elif i >= n:
        i = n - 1
    vd = coef[i, 3] * tx
    vd = vd + coef[i, 2]
    vd = vd * ty
    return (coef[i, 0] + coef[i, 1] * tx) + vd


@kernel
def evaluate(px, py, sx, sy, coef, nx, x0, y0, inv, threshold, has_window,
             times, obstacles, footprint, clear, min_clear, first_hit, end_clear, gap):
    """Per candidate k: ``min_clear[k]`` (min over rollout and stob path), ``first_hit[k]`` (first
    step with clearance <= ``threshold``, T if none), ``end_clear[k]`` (clearance at the last
    step) and ``gap[k]`` (smallest footprint-to-disc gap to ``obstacles`` (M, 5) float32 rows
    relative to the start pose, predicted at ``times``; inf without obstacles). Without a window
    (``has_window`` False) the clearance outputs are left alone. ``coef`` (cells, 4) holds the
    window's bilinear coefficients interleaved (one cache line per lookup); ``clear`` (T, K) is
    scratch. Loops run over candidates innermost: the (T, K) arrays are read along their rows."""
    t_n, k_n = px.shape
    m_n = obstacles.shape[0]
    if has_window:
        for i in range(t_n):
            for k in range(k_n):
                clear[i, k] = _lookup(coef, nx, x0, y0, inv, px[i, k], py[i, k])
        for k in range(k_n):
            min_clear[k] = np.inf
            first_hit[k] = t_n
            end_clear[k] = clear[t_n - 1, k]
        for i in range(t_n - 1, -1, -1):  # backwards: the last write is the first hit
            for k in range(k_n):
                v = clear[i, k]
                min_clear[k] = min(min_clear[k], v)
                if v <= threshold:
                    first_hit[k] = i
        for i in range(sx.shape[0]):
            for k in range(k_n):
                v = _lookup(coef, nx, x0, y0, inv, sx[i, k], sy[i, k])
                min_clear[k] = min(min_clear[k], v)
    for k in range(k_n):
        gap[k] = np.inf
    if m_n:
        d2 = np.empty(k_n, dtype=np.float32)
        for m in range(m_n):
            for k in range(k_n):
                d2[k] = np.inf
            for i in range(t_n):
                t = times[i]
                ox = obstacles[m, 0] + obstacles[m, 2] * t
                oy = obstacles[m, 1] + obstacles[m, 3] * t
                for k in range(k_n):
                    dx = px[i, k] - ox
                    dy = py[i, k] - oy
                    dx = dx * dx
                    dy = dy * dy
                    dx = dx + dy
                    if dx < d2[k]:
                        d2[k] = dx
            r = obstacles[m, 4]
            for k in range(k_n):
                g = np.float32(math.sqrt(d2[k])) - r
                if g < gap[k]:
                    gap[k] = g
        for k in range(k_n):
            gap[k] = gap[k] - footprint


def warm_up() -> None:
    """Compile (first run on a machine) or load (cached) the kernels."""
    t = np.array([0.1, 0.2], dtype=np.float32)
    px, py, sx, sy = (np.zeros((2, 2), dtype=np.float32) for _ in range(4))
    coef = np.ones((4, 4), dtype=np.float32)
    obs = np.ones((1, 5), dtype=np.float32)
    out = np.empty(2, dtype=np.float32)
    hit = np.empty(2, dtype=np.int64)
    evaluate(px, py, sx, sy, coef, 2, np.float32(0.0), np.float32(0.0), np.float32(1.0), np.float32(0.18),
             True, t, obs, np.float32(0.18), px.copy(), out, hit, out, out)
