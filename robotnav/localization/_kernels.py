"""The scan matcher's inner loops, compiled with numba (``cache=True``: compiled once per machine).

``normal_equations`` does what one Gauss-Newton iteration needs from every scan point: transform it by the
pose, read the clamped clearance field bilinearly (value and the exact gradient of that
interpolant), weight its residual with the robust loss, and accumulate ``J^T W J`` and
``J^T W r``, together with the figures the match is judged by (inliers, their squared residuals,
the weighted residual sum). A point outside the map, or farther than ``outlier_m`` from any
surface, gets no weight. Compiled, this is one pass over the points instead of some thirty numpy
passes, each with its call overhead (a 720-point scan: ~5 us instead of ~80 us per iteration).
``gauss_newton`` runs the iterations themselves (a 3x3 solve each), so a tracking match of
5-8 iterations costs about what one numpy iteration did.

The field is the padded, row-major clearance array of :class:`~robotnav.localization.scanmatch.
LikelihoodField` (one cell of zeros around the map); coordinates are in its grid frame (metres
from the map's lower-left corner). With ``NUMBA_DISABLE_JIT=1`` it runs as plain Python.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.compiled import kernel


@kernel
def normal_equations(px, py, x, y, th, flat, wp, hp, inv_res, w_m, h_m, offset_m, k, cauchy,
                     outlier_m, inlier_m):
    """(H, g, sum_w, sum_w_r2, n_inliers, sum_r2_inliers) at the pose (x, y, th) and loss scale k."""
    c = math.cos(th)
    s = math.sin(th)
    H = np.zeros((3, 3))
    g = np.zeros(3)
    h00 = h01 = h02 = h11 = h12 = h22 = 0.0
    g0 = g1 = g2 = 0.0
    sw = swrr = sr2_in = 0.0
    n_in = 0
    xmax = wp - 1.000001
    ymax = hp - 1.000001
    inv_k = 1.0 / k
    for i in range(px.shape[0]):
        rx = c * px[i] - s * py[i]
        ry = s * px[i] + c * py[i]
        qx = x + rx
        qy = y + ry
        gx = min(max(qx * inv_res + 0.5, 0.0), xmax)
        gy = min(max(qy * inv_res + 0.5, 0.0), ymax)
        x0 = int(gx)
        y0 = int(gy)
        tx = gx - x0
        ty = gy - y0
        idx = y0 * wp + x0
        v00 = flat[idx]
        v10 = flat[idx + 1]
        v01 = flat[idx + wp]
        v11 = flat[idx + wp + 1]
        dx0 = v10 - v00
        dx1 = v11 - v01
        a = v00 + tx * dx0
        b = v01 + tx * dx1
        r = a + ty * (b - a) - offset_m
        ar = abs(r)
        if not (qx >= 0.0 and qy >= 0.0 and qx < w_m and qy < h_m):
            continue
        if ar <= inlier_m:
            n_in += 1
            sr2_in += r * r
        if ar > outlier_m:
            continue
        if cauchy:
            u = ar * inv_k
            w = 1.0 / (1.0 + u * u)
        else:
            w = k / max(ar, k)  # Huber: 1 inside k, k/|r| beyond
        j0 = (dx0 + ty * (dx1 - dx0)) * inv_res
        j1 = (b - a) * inv_res
        j2 = j1 * rx - j0 * ry
        wj0 = w * j0
        wj1 = w * j1
        wj2 = w * j2
        h00 += wj0 * j0
        h01 += wj0 * j1
        h02 += wj0 * j2
        h11 += wj1 * j1
        h12 += wj1 * j2
        h22 += wj2 * j2
        g0 += wj0 * r
        g1 += wj1 * r
        g2 += wj2 * r
        sw += w
        swrr += w * r * r
    H[0, 0] = h00
    H[0, 1] = H[1, 0] = h01
    H[0, 2] = H[2, 0] = h02
    H[1, 1] = h11
    H[1, 2] = H[2, 1] = h12
    H[2, 2] = h22
    g[0] = g0
    g[1] = g1
    g[2] = g2
    return H, g, sw, swrr, n_in, sr2_in


@kernel
def _solve_spd3(H, g, lam):
    """x with (H + lam I) x = g by Cholesky; ok False if the matrix is not positive definite."""
    a00 = H[0, 0] + lam
    a11 = H[1, 1] + lam
    a22 = H[2, 2] + lam
    out = np.zeros(3)
    if not a00 > 0.0:
        return out, False
    l00 = math.sqrt(a00)
    l10 = H[1, 0] / l00
    l20 = H[2, 0] / l00
    d1 = a11 - l10 * l10
    if not d1 > 0.0:
        return out, False
    l11 = math.sqrt(d1)
    l21 = (H[2, 1] - l20 * l10) / l11
    d2 = a22 - l20 * l20 - l21 * l21
    if not d2 > 0.0:
        return out, False
    l22 = math.sqrt(d2)
    y0 = g[0] / l00
    y1 = (g[1] - l10 * y0) / l11
    y2 = (g[2] - l20 * y0 - l21 * y1) / l22
    out[2] = y2 / l22
    out[1] = (y1 - l21 * out[2]) / l11
    out[0] = (y0 - l10 * out[1] - l20 * out[2]) / l00
    return out, True


@kernel
def gauss_newton(px, py, x, y, th, flat, wp, hp, inv_res, w_m, h_m, offset_m, cauchy, outlier_m,
                 inlier_m, k0, robust_scale_m, max_iterations, converge_m, converge_rad):
    """Iteratively reweighted Gauss-Newton from (x, y, th): the robust scale starts at ``k0`` and
    halves down to ``robust_scale_m``; a step is at most 0.2 m / 0.2 rad (trust region); stops
    when a step at the final scale is below ``converge_m`` and ``converge_rad``, or on a singular
    system. Returns (x, y, th, iterations)."""
    it = 0
    for it in range(1, max_iterations + 1):
        k = max(robust_scale_m, k0 * 0.5 ** (it - 1))
        H, g, _, _, _, _ = normal_equations(px, py, x, y, th, flat, wp, hp, inv_res, w_m, h_m,
                                            offset_m, k, cauchy, outlier_m, inlier_m)
        lam = 1e-9 * (H[0, 0] + H[1, 1] + H[2, 2]) + 1e-12
        step, ok = _solve_spd3(H, g, lam)
        if not ok or not (math.isfinite(step[0]) and math.isfinite(step[1]) and math.isfinite(step[2])):
            break
        sx, sy, st = -step[0], -step[1], -step[2]
        nxy = math.sqrt(sx * sx + sy * sy)
        if nxy > 0.2:
            sx *= 0.2 / nxy
            sy *= 0.2 / nxy
        st = min(max(st, -0.2), 0.2)
        x += sx
        y += sy
        th += st
        if k == robust_scale_m and nxy < converge_m and abs(st) < converge_rad:
            break
    return x, y, th, it


@kernel
def base_points(r, ca, sa, idx, mx, my, cm, sm):
    """Endpoints (N, 2) in base_link of the beams ``idx`` (ranges ``r``, one per beam of ``idx``;
    the beams' cos/sin ``ca``/``sa``) through the mount ``mx, my`` (cos/sin ``cm, sm``): the
    arithmetic of ``LaserScan.points_base`` (``r cos a``, ``r sin a``, then the mount's
    ``Pose2D.transform_points``), one pass instead of a dozen numpy calls."""
    n = idx.shape[0]
    out = np.empty((n, 2))
    for i in range(n):
        j = idx[i]
        lx = r[i] * ca[j]
        ly = r[i] * sa[j]
        out[i, 0] = mx + cm * lx - sm * ly
        out[i, 1] = my + sm * lx + cm * ly
    return out


@kernel
def deskew(pts, dts, vx, vy, wz):
    """:func:`robotnav.localization.scanmatch.deskew` point by point, the same operations in the
    same order (one pass instead of a dozen numpy calls on a ~700-point scan)."""
    n = pts.shape[0]
    out = np.empty((n, 2))
    straight = abs(wz) < 1e-9
    for i in range(n):
        t = dts[i]
        th = wz * t
        c = math.cos(th)
        s = math.sin(th)
        if straight:
            dx = vx * t
            dy = vy * t
        else:
            dx = (vx * s - vy * (1.0 - c)) / wz
            dy = (vx * (1.0 - c) + vy * s) / wz
        out[i, 0] = dx + c * pts[i, 0] - s * pts[i, 1]
        out[i, 1] = dy + s * pts[i, 0] + c * pts[i, 1]
    return out


@kernel
def smallest_eigenvalue(H):
    """The smallest eigenvalue of the symmetric 3 x 3 ``H`` (finite), by cyclic Jacobi rotations
    (accurate to a few ulps of its norm, as LAPACK's ``dsyevd`` behind ``np.linalg.eigvalsh``,
    whose cold call in the control cycle cost ~50 us for a 3 x 3 matrix)."""
    a = H.copy()
    for _ in range(50):
        off = a[0, 1] * a[0, 1] + a[0, 2] * a[0, 2] + a[1, 2] * a[1, 2]
        if off == 0.0:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            apq = a[p, q]
            if apq == 0.0:
                continue
            theta = (a[q, q] - a[p, p]) / (2.0 * apq)
            t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + math.sqrt(theta * theta + 1.0))
            c = 1.0 / math.sqrt(t * t + 1.0)
            s = t * c
            for r in range(3):  # columns p and q
                arp, arq = a[r, p], a[r, q]
                a[r, p] = c * arp - s * arq
                a[r, q] = s * arp + c * arq
            for r in range(3):  # rows p and q
                apr, aqr = a[p, r], a[q, r]
                a[p, r] = c * apr - s * aqr
                a[q, r] = s * apr + c * aqr
            a[p, q] = a[q, p] = 0.0
    return min(a[0, 0], min(a[1, 1], a[2, 2]))


def warm_up() -> None:
    """Compile (or load from the cache) before the first control cycle needs it."""
    flat = np.zeros(16)
    pts = np.zeros(2)
    normal_equations(pts, pts, 0.5, 0.5, 0.0, flat, 4, 4, 10.0, 0.2, 0.2, 0.05, 0.03, True, 0.4, 0.08)
    normal_equations(pts, pts, 0.5, 0.5, 0.0, flat, 4, 4, 10.0, 0.2, 0.2, 0.05, 0.03, False, 0.4, 0.08)
    gauss_newton(pts, pts, 0.5, 0.5, 0.0, flat, 4, 4, 10.0, 0.2, 0.2, 0.05, True, 0.4, 0.08, 0.25, 0.03,
                 2, 1e-4, 1e-4)
    deskew(np.zeros((2, 2)), pts, 0.1, 0.0, 0.5)
    base_points(pts, pts, pts, np.arange(2), 0.1, 0.0, 1.0, 0.0)
    smallest_eigenvalue(np.eye(3))
