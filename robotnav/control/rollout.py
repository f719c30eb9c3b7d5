"""Constant-twist rollouts of many candidate velocities at once (paper eq. 6, integrated exactly).

A body twist (vx, vy, wz) held from pose (x0, y0, th0) traces, in the map frame,

    th(t) = th0 + wz t
    p(t)  = p0 + S(t) u + C(t) J u,   S = sin(wz t) / wz,  C = (1 - cos(wz t)) / wz

with u = R(th0) (vx, vy) the initial map-frame velocity and J the +90 degree rotation. This is
the same arc as :func:`robotnav.control.kinematics.integrate_twist`, with no Euler drift, and it
needs no loop at all: every candidate and time step is one array expression.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.control.workspace import Workspace, scratch

_SMALL_WZ = 1e-9


def rollout_xy(x0: float, y0: float, yaw0: float, v: np.ndarray, times: np.ndarray,
               dtype=np.float64, work: Workspace | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``(px, py)``, each ``(T, K)`` (time-major), of candidates ``v[K, 3]`` at ``times``:
    ``(T,)`` common to all candidates or ``(T, K)`` per candidate.

    Coordinates are relative to ``(x0, y0)`` (add them back for map coordinates): keeping them
    small lets callers use float32 without losing precision far from the map origin. Time-major
    layout makes the reductions over time (minimum clearance, first hit) fast row operations.
    ``S`` and ``C`` use the half angle (``S = 2 sin(h) cos(h) / wz``, ``C = 2 sin(h)^2 / wz``,
    ``h = wz t / 2``), which has no cancellation for small ``wz``; ``wz = 0`` is nudged to a
    negligible 1e-9 rad/s so one expression serves straight lines too. With ``work`` the results
    are views of its buffers (valid until its next use).
    """
    buf = scratch(work)
    v = np.asarray(v, dtype=float)
    vx, vy, wz = v[:, 0], v[:, 1], v[:, 2]
    shape = (np.shape(times)[0], len(v))
    c0, s0 = math.cos(yaw0), math.sin(yaw0)
    ux = (c0 * vx - s0 * vy).astype(dtype)      # (K,) initial map-frame velocity
    uy = (s0 * vx + c0 * vy).astype(dtype)
    w = np.where(np.abs(wz) < _SMALL_WZ, np.where(wz < 0, -_SMALL_WZ, _SMALL_WZ), wz)
    two_over_w = (2.0 / w).astype(dtype)
    t = np.asarray(times, dtype=dtype)
    h = np.multiply(t[:, None] if t.ndim == 1 else t, (0.5 * w).astype(dtype)[None, :],
                    out=buf("roll_a", shape, dtype))
    sh = np.sin(h, out=buf("roll_b", shape, dtype))
    S = np.cos(h, out=h)
    S *= sh
    S *= two_over_w
    C = np.multiply(sh, sh, out=sh)
    C *= two_over_w
    px = np.multiply(S, ux, out=buf("roll_px", shape, dtype))
    tmp = np.multiply(C, uy, out=buf("roll_tmp", shape, dtype))
    px -= tmp
    py = np.multiply(S, uy, out=buf("roll_py", shape, dtype))
    np.multiply(C, ux, out=tmp)
    py += tmp
    return px, py
