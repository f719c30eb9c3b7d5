"""Scan-to-map matching: Gauss-Newton on the likelihood (distance) field, with a robust loss.

The residual of a scan endpoint ``q`` is its distance to the map's surface,
``r = D(q) - offset``, where ``D`` is the static map's clearance field (metres to the nearest
blocked cell centre, clamped at ``field_max_m``) and ``offset`` is the half cell between a cell
centre and the cell's face, where a lidar beam actually stops. ``D`` is read bilinearly and its
gradient is the exact gradient of that interpolant. For a pose ``(x, y, yaw)`` the point is
``q = R(yaw) p + t`` and the Jacobian row is ``[dD/dx, dD/dy, dD/dq . (-(q_y - y), q_x - x)]``.

Each iteration solves ``(J^T W J) delta = -J^T W r`` (iteratively reweighted least squares) with
robust weights, Cauchy by default (``w = 1 / (1 + (r/c)^2)``: a far point's pull fades, where
Huber's stays constant), whose scale ``c`` starts wide (so that a rough prior still pulls points
onto walls) and halves down to ``robust_scale_m``; points farther than ``outlier_m`` from any
surface (moving people, unmapped furniture) get no weight at all.
A coarse exhaustive search over a small pose window runs first when the prior is uncertain
(start-up, recovery). The covariance is ``s^2 (J^T W J)^-1`` with ``s^2`` the weighted residual
variance, inflated by ``cov_scale`` (neighbouring residuals are correlated) plus a floor.

A match is rejected (``ok`` False, ``reason`` set) with too few points or inliers, a high inlier
RMS, or a weak direction in ``J^T W J`` (a corridor, a single wall). The per-point work of an
iteration is one compiled pass (``_kernels``); the search is vectorised over candidate poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robotnav.core.types import Pose2D
from robotnav.localization import _kernels
from robotnav.localization.params import ScanMatchParams
from robotnav.maps.grid import OccupancyGrid


@dataclass(frozen=True, eq=False)
class MatchResult:
    ok: bool
    pose: Pose2D                  # base_link in the map frame
    cov: np.ndarray               # (3, 3) over (x, y, yaw)
    reason: str = ""              # why it was rejected: few_points, bad_prior, few_inliers, high_residual, degenerate
    n_points: int = 0
    inliers: int = 0
    inlier_fraction: float = 0.0
    rms_m: float = math.inf
    iterations: int = 0
    searched: bool = False
    information: float = 0.0      # smallest eigenvalue of J^T W J


class LikelihoodField:
    """The clamped clearance field of a grid, with bilinear value and gradient at many points.

    Works in the grid's own frame (origin at the lower-left corner, axes along the cells).
    """

    def __init__(self, grid: OccupancyGrid, field_max_m: float, surface_offset_cells: float) -> None:
        self.resolution = float(grid.resolution)
        self.origin = grid.origin
        self.origin_inv = grid.origin.inverse()
        vals = np.minimum(np.asarray(grid.distance.values, dtype=float), field_max_m)
        padded = np.pad(vals, 1, mode="constant", constant_values=0.0)  # outside = blocked
        self.flat = np.ascontiguousarray(padded).ravel()  # (the compiled kernel reads these too)
        self.wp = padded.shape[1]
        self.hp = padded.shape[0]
        self.width_m = vals.shape[1] * self.resolution
        self.height_m = vals.shape[0] * self.resolution
        self.offset_m = surface_offset_cells * self.resolution

    def lookup(self, qx: np.ndarray, qy: np.ndarray):
        """(residual, d/dx, d/dy, inside) at grid-frame points; residual = D - surface offset."""
        inv = 1.0 / self.resolution
        gx = np.clip(qx * inv + 0.5, 0.0, self.wp - 1.000001)
        gy = np.clip(qy * inv + 0.5, 0.0, self.hp - 1.000001)
        x0 = gx.astype(np.intp)
        y0 = gy.astype(np.intp)
        tx = gx - x0
        ty = gy - y0
        idx = y0 * self.wp + x0
        f = self.flat
        v00 = f.take(idx)
        v10 = f.take(idx + 1)
        v01 = f.take(idx + self.wp)
        v11 = f.take(idx + (self.wp + 1))
        dx0 = v10 - v00
        dx1 = v11 - v01
        a = v00 + tx * dx0
        b = v01 + tx * dx1
        d = a + ty * (b - a)
        ddx = (dx0 + ty * (dx1 - dx0)) * inv
        ddy = (b - a) * inv
        inside = (qx >= 0.0) & (qy >= 0.0) & (qx < self.width_m) & (qy < self.height_m)
        return d - self.offset_m, ddx, ddy, inside


def _stride(n: int, k: int) -> np.ndarray:
    """At most ``k`` indices spread evenly over ``range(n)``."""
    if n <= k:
        return np.arange(n)
    return np.linspace(0, n - 1, k).round().astype(np.intp)


class ScanMatcher:
    def __init__(self, grid: OccupancyGrid, params: ScanMatchParams) -> None:
        self.p = params
        self.field = LikelihoodField(grid, params.field_max_m, params.surface_offset_cells)
        self._cov_floor = np.diag([params.min_std_m ** 2, params.min_std_m ** 2, params.min_std_rad ** 2])
        _kernels.warm_up()

    # ------------------------------------------------------------------------------------------
    def match(self, points_base: np.ndarray, prior: Pose2D, prior_std_m: float = 0.0,
              prior_std_rad: float = 0.0) -> MatchResult:
        """Align base-frame endpoints ``points_base`` (N, 2) to the map, starting at ``prior``."""
        p = self.p
        pts = np.asarray(points_base, dtype=float).reshape(-1, 2)
        if not np.isfinite(pts).all():  # (the usual scan has no bad rows: no copy then)
            pts = pts[np.all(np.isfinite(pts), axis=1)]
        if len(pts) < p.min_inliers:
            return MatchResult(False, prior, np.eye(3), "few_points", n_points=len(pts))
        if not (math.isfinite(prior.x) and math.isfinite(prior.y) and math.isfinite(prior.yaw)):
            return MatchResult(False, prior, np.eye(3), "bad_prior", n_points=len(pts))
        if len(pts) > p.max_points:  # (else every row: no index array, no copy)
            pts = pts[_stride(len(pts), p.max_points)]
        px, py = pts[:, 0].copy(), pts[:, 1].copy()

        local = self.field.origin_inv.compose(prior)
        x, y, th = local.x, local.y, local.yaw
        searched = prior_std_m > p.search_when_std_m or prior_std_rad > p.search_when_std_rad
        if searched:
            x, y, th = self._search(pts, x, y, th)

        k0 = min(max(3.0 * prior_std_m, p.robust_scale_m), p.initial_scale_m)
        if searched:
            k0 = max(k0, 2.0 * p.search_step_m)
        f = self.field
        x, y, th, it = _kernels.gauss_newton(
            px, py, x, y, th, f.flat, f.wp, f.hp, 1.0 / f.resolution, f.width_m, f.height_m, f.offset_m,
            p.loss == "cauchy", p.outlier_m, p.inlier_m, k0, p.robust_scale_m, p.max_iterations,
            p.converge_m, p.converge_rad)
        return self._assess(px, py, x, y, th, it, searched)

    # ------------------------------------------------------------------------------------------
    def _normal_equations(self, px, py, x, y, th, k):
        """(J^T W J, J^T W r, sum w, sum w r^2, inliers, sum of inliers' r^2) at a grid-frame pose."""
        p, f = self.p, self.field
        return _kernels.normal_equations(px, py, x, y, th, f.flat, f.wp, f.hp, 1.0 / f.resolution,
                                         f.width_m, f.height_m, f.offset_m, k, p.loss == "cauchy",
                                         p.outlier_m, p.inlier_m)

    def _assess(self, px, py, x, y, th, iterations, searched) -> MatchResult:
        p = self.p
        H, _, sw, swrr, n_in, sr2_in = self._normal_equations(px, py, x, y, th, p.robust_scale_m)
        pose = self.field.origin.compose(Pose2D(x, y, th))
        n = len(px)
        frac = n_in / n if n else 0.0
        rms = math.sqrt(sr2_in / n_in) if n_in else math.inf
        info = _kernels.smallest_eigenvalue(H) if np.isfinite(H).all() else 0.0  # eigvalsh(H)[0]
        common = dict(n_points=n, inliers=n_in, inlier_fraction=frac, rms_m=rms, iterations=iterations,
                      searched=searched, information=info)
        if n_in < p.min_inliers or frac < p.min_inlier_fraction:
            return MatchResult(False, pose, np.eye(3), "few_inliers", **common)
        if rms > p.max_rms_m:
            return MatchResult(False, pose, np.eye(3), "high_residual", **common)
        if not info >= p.min_information:
            return MatchResult(False, pose, np.eye(3), "degenerate", **common)
        s2 = swrr / max(sw - 3.0, 1.0)
        cov = p.cov_scale * s2 * np.linalg.inv(H)
        cov = 0.5 * (cov + cov.T) + self._cov_floor
        oy = self.field.origin.yaw
        if oy != 0.0:
            c, s = math.cos(oy), math.sin(oy)
            rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            cov = rot @ cov @ rot.T
        return MatchResult(True, pose, cov, "", **common)

    def _search(self, pts: np.ndarray, x0: float, y0: float, th0: float) -> tuple[float, float, float]:
        """Best pose on a grid of candidates around the prior (truncated quadratic cost)."""
        p = self.p
        sub = pts[_stride(len(pts), p.search_points)]
        dth = np.arange(-p.search_yaw_rad, p.search_yaw_rad + 1e-9, p.search_step_rad)
        dxy = np.arange(-p.search_xy_m, p.search_xy_m + 1e-9, p.search_step_m)
        ths = th0 + dth
        c, s = np.cos(ths)[:, None], np.sin(ths)[:, None]
        rx = c * sub[:, 0] - s * sub[:, 1]          # (K_th, M)
        ry = s * sub[:, 0] + c * sub[:, 1]
        gx, gy = np.meshgrid(x0 + dxy, y0 + dxy, indexing="ij")
        tx, ty = gx.ravel(), gy.ravel()              # (K_t,)
        qx = rx[:, None, :] + tx[None, :, None]      # (K_th, K_t, M)
        qy = ry[:, None, :] + ty[None, :, None]
        r, _, _, inside = self.field.lookup(qx.ravel(), qy.ravel())
        cap = max(p.search_step_m, p.robust_scale_m) ** 2
        cost = np.where(inside, np.minimum(r * r, cap), cap).reshape(qx.shape).sum(axis=2)
        i_th, i_t = np.unravel_index(int(np.argmin(cost)), cost.shape)
        return float(tx[i_t]), float(ty[i_t]), float(ths[i_th])


def deskew(pts: np.ndarray, dts: np.ndarray, vx: float, vy: float, wz: float) -> np.ndarray:
    """Move base-frame points measured ``dts`` (s) after the reference time into the reference
    base frame, assuming the body twist (vx, vy, wz) is constant over the revolution."""
    dts = np.asarray(dts, dtype=float)
    th = wz * dts
    c, s = np.cos(th), np.sin(th)
    if abs(wz) < 1e-9:
        dx, dy = vx * dts, vy * dts
    else:
        dx = (vx * s - vy * (1.0 - c)) / wz
        dy = (vx * (1.0 - c) + vy * s) / wz
    out = np.empty_like(pts)
    out[:, 0] = dx + c * pts[:, 0] - s * pts[:, 1]
    out[:, 1] = dy + s * pts[:, 0] + c * pts[:, 1]
    return out
