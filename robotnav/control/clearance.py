"""Clearance around the robot from the static field and the latest scan, for the DWA rollouts.

One small axis-aligned window centred on the robot holds, per cell, the distance (m) to the
nearest obstacle: the static map's clearance field cropped to the window, and the distance to the
nearest scan endpoint (the endpoints rasterised into the window's cells, then one Euclidean
distance transform), whichever is smaller. Every rollout point is then one bilinear lookup in
that window, so the cost is one EDT of a ~90 x 90 window plus K*T lookups, independent of the
number of scan points. (Measured against a cKDTree of the scan points in ``robotnav bench dwa``:
the raster is about 100x faster for 2000 x 20 query points.)

Both sources measure distance between cell centres, as :class:`robotnav.maps.grid.DistanceField`
does; the window subtracts half a cell so that values are distances to the obstacle cell's
boundary (exact for a wall face along the grid, conservative elsewhere by up to 0.2 cells, and
a scan point's own rasterisation error is at most half a cell diagonal).
Outside the static map reads 0 (blocked), as in ``DistanceField.distance_at``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from robotnav.control.workspace import Workspace, scratch
from robotnav.maps.grid import DistanceField


class ClearanceWindow:
    """Distances (m) at the centres of an axis-aligned grid: cell (ix, iy) centre at
    ``(x0 + ix * res, y0 + iy * res)``; ``values[iy, ix]``.

    Bilinear lookups use per-cell coefficients computed once per window, so each query point
    costs four gathers with one index and three multiply-adds:
    ``v = a + tx * b + ty * (c + tx * d)`` over the cell whose lower-left centre is (ix, iy).
    """

    def __init__(self, values: np.ndarray, x0: float, y0: float, resolution: float,
                 _coeffs: tuple | None = None) -> None:
        self.values = np.ascontiguousarray(values, dtype=np.float32)
        self.x0, self.y0, self.resolution = float(x0), float(y0), float(resolution)
        if _coeffs is None:
            ny, nx = self.values.shape
            v = np.empty((ny + 1, nx + 1), dtype=np.float32)  # edge-padded by one row and column
            v[:ny, :nx] = self.values
            v[ny, :nx] = self.values[-1]
            v[:, nx] = v[:, nx - 1]
            v00, v01, v10, v11 = v[:-1, :-1], v[:-1, 1:], v[1:, :-1], v[1:, 1:]
            _coeffs = tuple(np.ascontiguousarray(c).ravel() for c in
                            (v00, v01 - v00, v10 - v00, v00 - v01 - v10 + v11))
        self._coeffs = _coeffs

    def relative_to(self, x: float, y: float) -> ClearanceWindow:
        """The same window in coordinates relative to map point (x, y) (shares the values)."""
        return ClearanceWindow(self.values, self.x0 - x, self.y0 - y, self.resolution, self._coeffs)

    def at_point(self, x: float, y: float) -> float:
        """Bilinear clearance at one point (clamped to the window)."""
        ny, nx = self.values.shape
        fx = min(max((x - self.x0) / self.resolution, 0.0), nx - 1.0)
        fy = min(max((y - self.y0) / self.resolution, 0.0), ny - 1.0)
        ix, iy = min(int(fx), nx - 1), min(int(fy), ny - 1)
        tx, ty = fx - ix, fy - iy
        i = iy * nx + ix
        a, b, c, d = (float(k[i]) for k in self._coeffs)
        return a + tx * b + ty * (c + tx * d)

    def at(self, px: np.ndarray, py: np.ndarray, work: Workspace | None = None) -> np.ndarray:
        """Bilinear clearance at points ``px, py`` (equal shapes, float32) inside the window.

        With ``work`` the result is a view of its buffer ``"clear"`` (valid until its next use).
        """
        buf = scratch(work)
        shape = np.shape(px)
        ny, nx = self.values.shape
        inv = np.float32(1.0 / self.resolution)
        tx = np.subtract(px, np.float32(self.x0), out=buf("clr_fx", shape))
        ty = np.subtract(py, np.float32(self.y0), out=buf("clr_fy", shape))
        tx *= inv
        ty *= inv
        gx = np.floor(tx, out=buf("clr_gx", shape))
        gy = np.floor(ty, out=buf("clr_gy", shape))
        tx -= gx
        ty -= gy
        idx = buf("clr_idx", shape, np.intp)
        jdx = buf("clr_jdx", shape, np.intp)
        np.copyto(idx, gy, casting="unsafe")
        np.copyto(jdx, gx, casting="unsafe")
        idx *= nx
        idx += jdx                    # flat index of the lower-left neighbour
        a, b, c, d = self._coeffs
        # points beyond the window read its border cells (mode="clip"); callers size the window
        # so that none are beyond it
        out = np.take(a, idx, out=buf("clear", shape), mode="clip")
        vb = np.take(b, idx, out=gx, mode="clip")
        vc = np.take(c, idx, out=gy, mode="clip")
        vd = np.take(d, idx, out=buf("clr_vd", shape), mode="clip")
        vd *= tx
        vd += vc
        vd *= ty                      # ty (c + tx d)
        vb *= tx
        out += vb
        out += vd
        return out


def build_window(bounds, static_field: DistanceField | None, scan_points_xy: np.ndarray | None,
                 resolution_m: float) -> ClearanceWindow | None:
    """The clearance window covering ``bounds = (xmin, ymin, xmax, ymax)`` (map frame), or None
    when neither source is given.

    Scan points outside the window are ignored, so a value is exact where it is below the
    distance from its cell to the window's border, and at least that distance elsewhere: pad the
    bounds of the query points by the largest clearance you need exactly. With a static field
    whose origin is not rotated the window uses that field's own cell lattice (a crop, no
    resampling); otherwise cells of ``resolution_m`` and a resampled field.
    """
    has_scan = scan_points_xy is not None and len(scan_points_xy) > 0
    if static_field is None and not has_scan:
        return None
    xmin, ymin, xmax, ymax = (float(b) for b in bounds)
    if static_field is not None and static_field.origin.yaw == 0.0:
        res = static_field.resolution
        ox, oy = static_field.origin.x, static_field.origin.y
    else:
        res, ox, oy = resolution_m, 0.0, 0.0
    ix0 = math.floor((xmin - ox) / res - 0.5)
    iy0 = math.floor((ymin - oy) / res - 0.5)
    nx = math.floor((xmax - ox) / res - 0.5) - ix0 + 2
    ny = math.floor((ymax - oy) / res - 0.5) - iy0 + 2
    x0, y0 = ox + (ix0 + 0.5) * res, oy + (iy0 + 0.5) * res  # centre of window cell (0, 0)
    if static_field is None:
        values = None
    elif static_field.origin.yaw == 0.0:
        values = _crop(static_field.values, ix0, iy0, nx, ny)
    else:
        gx, gy = np.meshgrid(x0 + res * np.arange(nx), y0 + res * np.arange(ny))
        values = static_field.distance_at(np.stack([gx, gy], axis=-1)).astype(np.float32)
    if scan_points_xy is not None and has_scan:
        scan_d = _scan_distance(scan_points_xy, x0, y0, res, nx, ny)
        if scan_d is not None:
            values = scan_d if values is None else np.minimum(values, scan_d)
    if values is None:  # only scan points, all of them outside the window
        values = np.full((ny, nx), np.float32(min(xmax - xmin, ymax - ymin) / 2))
    else:  # from the obstacle cell's boundary, not its centre: a wall face is half a cell nearer
        values = np.maximum(values - np.float32(0.5 * res), np.float32(0.0))
    return ClearanceWindow(values, x0, y0, res)


def _crop(field: np.ndarray, ix0: int, iy0: int, nx: int, ny: int) -> np.ndarray:
    """``field[iy0:iy0+ny, ix0:ix0+nx]`` with 0 (blocked) where the window leaves the map."""
    out = np.zeros((ny, nx), dtype=np.float32)
    h, w = field.shape
    sx0, sy0 = max(ix0, 0), max(iy0, 0)
    sx1, sy1 = min(ix0 + nx, w), min(iy0 + ny, h)
    if sx1 > sx0 and sy1 > sy0:
        out[sy0 - iy0:sy1 - iy0, sx0 - ix0:sx1 - ix0] = field[sy0:sy1, sx0:sx1]
    return out


def _scan_distance(points: np.ndarray, x0: float, y0: float, res: float, nx: int,
                   ny: int) -> np.ndarray | None:
    """Distance from each window cell centre to the nearest cell holding a scan point."""
    ix = np.floor((points[:, 0] - x0) / res + 0.5).astype(np.intp)
    iy = np.floor((points[:, 1] - y0) / res + 0.5).astype(np.intp)
    inside = (ix >= 0) & (iy >= 0) & (ix < nx) & (iy < ny)
    if not inside.any():
        return None
    free = np.ones((ny, nx), dtype=bool)
    free[iy[inside], ix[inside]] = False
    return (ndimage.distance_transform_edt(free) * res).astype(np.float32)
