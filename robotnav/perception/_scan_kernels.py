"""Perception's per-point work on a scan as compiled kernels (numba, ``cache=True``).

A scan is some 700 points, and each numpy call on them costs more in overhead than in arithmetic;
the stages below each did a dozen to a few dozen such calls. Each kernel is one pass doing the same
arithmetic, operation for operation, so its results are the numpy formulation's bit for bit
(``tests/test_perception_scan_kernels.py`` compares them on random inputs):

- :func:`distance_at`: :meth:`robotnav.maps.grid.DistanceField.distance_at` (bilinear, 0 outside);
- :func:`scan_points`: :func:`robotnav.perception.scan_points.scan_to_points` after its trig
  (the beams through the mount, de-skewed, into the map), the points' map distances and the
  masks :meth:`robotnav.perception.perception.Perception.update` takes of them;
- :func:`explained_turned`: the second test of :func:`robotnav.perception.explain.unexplained`
  (the point turned about the sensor, and the map along its beam).

With ``NUMBA_DISABLE_JIT=1`` it runs as plain Python.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.compiled import kernel
from robotnav.maps.grid import DistanceField


@kernel(inline="always")
def _corner(ny_pad, nx_pad, ox, oy, c, s, rotated, res, h, w, x, y):
    """Where the bilinear lookup of one point reads a padded field: ``(k, x0, y0, tx, ty)``, ``k``
    0 inside the map, 1 outside it (reads 0), 2 not a number (``DistanceField.distance_at``'s
    arithmetic)."""
    dx = x - ox
    dy = y - oy
    if rotated:
        dx, dy = c * dx + s * dy, -s * dx + c * dy
    fx = dx / res
    fy = dy / res
    if not (fx == fx and fy == fy):
        return 2, 0, 0, 0.0, 0.0  # (numpy's lookup would index out of the array)
    if fx < 0 or fy < 0 or fx >= w or fy >= h:
        return 1, 0, 0, 0.0, 0.0
    gx = min(max(fx - 0.5 + 1.0, 0.0), nx_pad - 1.000001)
    gy = min(max(fy - 0.5 + 1.0, 0.0), ny_pad - 1.000001)
    x0 = int(gx)
    y0 = int(gy)
    return 0, x0, y0, gx - x0, gy - y0


@kernel(inline="always")
def _at(pad, ox, oy, c, s, rotated, res, h, w, x, y):
    """The bilinear lookup of one point (``DistanceField.distance_at``'s arithmetic)."""
    k, x0, y0, tx, ty = _corner(pad.shape[0], pad.shape[1], ox, oy, c, s, rotated, res, h, w, x, y)
    if k == 2:
        return np.nan
    if k == 1:
        return 0.0
    return (pad[y0, x0] * (1 - tx) * (1 - ty) + pad[y0, x0 + 1] * tx * (1 - ty)
            + pad[y0 + 1, x0] * (1 - tx) * ty + pad[y0 + 1, x0 + 1] * tx * ty)


@kernel(inline="always")
def _union_cell(pad, yp, xp, ey, ex, res):
    """The union field's value at padded index ``(yp, xp)``: the static field's, or the distance to
    the nearest extra cell (rows ``ey``, columns ``ex``) if that is smaller, as
    :func:`robotnav.perception._costmap_kernels.union_values` gives it (both ``res`` times the
    root of an integer squared distance in cells)."""
    v = pad[yp, xp]
    if v == 0.0:
        return v  # the border, or blocked in the static map
    e = np.inf
    for k in range(ey.shape[0]):
        dy = yp - 1 - ey[k]
        dx = xp - 1 - ex[k]
        d = float(dy * dy + dx * dx)
        if d < e:
            e = d
    local = math.sqrt(e) * res
    return local if local < v else v


@kernel
def union_at(pad, ox, oy, c, s, rotated, res, h, w, ey, ex, xy):
    """The bilinear lookup, at points ``xy`` (N, 2), of the static field (padded ``pad``) with the
    cells ``ey, ex`` blocked too, without the field: each of the four cells read is the union's
    value, so the result is the lookup in the union's field, bit for bit."""
    n = xy.shape[0]
    out = np.empty(n)
    for i in range(n):
        k, x0, y0, tx, ty = _corner(pad.shape[0], pad.shape[1], ox, oy, c, s, rotated, res, h, w,
                                    xy[i, 0], xy[i, 1])
        if k == 2:
            out[i] = np.nan
            continue
        if k == 1:
            out[i] = 0.0
            continue
        v00 = _union_cell(pad, y0, x0, ey, ex, res)
        v10 = _union_cell(pad, y0, x0 + 1, ey, ex, res)
        v01 = _union_cell(pad, y0 + 1, x0, ey, ex, res)
        v11 = _union_cell(pad, y0 + 1, x0 + 1, ey, ex, res)
        out[i] = (v00 * (1 - tx) * (1 - ty) + v10 * tx * (1 - ty)
                  + v01 * (1 - tx) * ty + v11 * tx * ty)
    return out


@kernel
def _distance_at(pad, ox, oy, c, s, rotated, res, h, w, xy):
    n = xy.shape[0]
    out = np.empty(n)
    for i in range(n):
        out[i] = _at(pad, ox, oy, c, s, rotated, res, h, w, xy[i, 0], xy[i, 1])
    return out


def _geometry(field: DistanceField) -> tuple[np.ndarray, float, float, float, float, bool, float, int, int]:
    o = field.origin
    h, w = field.values.shape
    return (field.padded, float(o.x), float(o.y), math.cos(o.yaw), math.sin(o.yaw), o.yaw != 0.0,
            field.resolution, h, w)


def distance_at(field: DistanceField, xy: np.ndarray) -> np.ndarray:
    """``field.distance_at(xy)`` for points ``xy[..., 2]``."""
    xy = np.asarray(xy, dtype=float)
    flat = np.ascontiguousarray(xy.reshape(-1, 2))
    pad, ox, oy, c, s, rotated, res, h, w = _geometry(field)
    return _distance_at(pad, ox, oy, c, s, rotated, res, h, w, flat).reshape(xy.shape[:-1])


@kernel
def scan_points(r, ca, sa, idx, dt, c, s, mx, my, cm, sm, vx, vy, wz, px, py, cp, sp, pad, ox, oy, c0, s0,
                rotated, res, h, w, self_m, ignore_m, ignore_per_m, tracking_m):
    """Per valid beam (range ``r``, beam cos/sin ``ca[idx]``/``sa[idx]``, time ``dt`` from the reference
    and the cos/sin ``c``/``s`` of ``wz * dt``): its endpoint in base_link at the reference time
    (through the mount ``mx, my, cm, sm``, along the arc of the body twist ``vx, vy, wz``), in the
    map (the pose ``px, py, cp, sp``), its distance from the map's obstacles (the field's
    geometry), and whether it is real (beyond ``self_m`` of the base), marks the layer (and more
    than ``ignore_m + ignore_per_m * r`` off the map) and is near enough to track
    (``tracking_m``). The arithmetic of the numpy formulation, operation for operation."""
    n = r.shape[0]
    pb = np.empty((n, 2))
    pm = np.empty((n, 2))
    d_map = np.empty(n)
    real = np.empty(n, dtype=np.bool_)
    mark = np.empty(n, dtype=np.bool_)
    near = np.empty(n, dtype=np.bool_)
    straight = abs(wz) < 1e-9
    for i in range(n):
        lx = r[i] * ca[idx[i]]
        ly = r[i] * sa[idx[i]]
        bx = mx + cm * lx - sm * ly
        by = my + sm * lx + cm * ly
        if straight:
            dx = vx * dt[i]
            dy = vy * dt[i]
        else:
            c1 = 1.0 - c[i]
            dx = (vx * s[i] - vy * c1) / wz
            dy = (vx * c1 + vy * s[i]) / wz
        b0 = dx + c[i] * bx - s[i] * by
        b1 = dy + s[i] * bx + c[i] * by
        pb[i, 0] = b0
        pb[i, 1] = b1
        m0 = px + cp * b0 - sp * b1
        m1 = py + sp * b0 + cp * b1
        pm[i, 0] = m0
        pm[i, 1] = m1
        d = _at(pad, ox, oy, c0, s0, rotated, res, h, w, m0, m1)
        d_map[i] = d
        # (hypot is at least either coordinate's size, so either one beyond self_m decides)
        ok = abs(b0) > self_m or abs(b1) > self_m or np.hypot(b0, b1) > self_m
        real[i] = ok
        mark[i] = ok and d > ignore_m + ignore_per_m * r[i]
        near[i] = ok and r[i] <= tracking_m
    return pb, pm, d_map, real, mark, near


def union_distance_at(field: DistanceField, rows: np.ndarray, cols: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """``union.distance_at(xy)`` for the union of the map of ``field`` (its clearance) and the
    cells ``rows, cols`` (at least one; none blocked in that map), without the union's field
    (:func:`union_at`)."""
    flat = np.ascontiguousarray(np.asarray(xy, dtype=float).reshape(-1, 2))
    return union_at(*_geometry(field), rows, cols, flat)


@kernel
def _explained_turned(pad, ox, oy, c0, s0, rotated, res, h, w, px, py, sx, sy, cos_a, sin_a, ux, uy,
                      along, thr):
    n = px.shape[0]
    out = np.empty(n, dtype=np.bool_)
    for k in range(n):
        # unexplained if the map is farther than thr all along its beam, or from every turned
        # copy: each test stops at its first lookup that decides it
        free_along = True
        for j in range(along.shape[0]):
            v = _at(pad, ox, oy, c0, s0, rotated, res, h, w, px[k] + along[j] * ux[k], py[k] + along[j] * uy[k])
            if not v > thr[k]:
                free_along = False
                break
        if free_along:
            out[k] = True
            continue
        relx = px[k] - sx
        rely = py[k] - sy
        none_near = True
        for j in range(cos_a.shape[0]):
            c, s = cos_a[j], sin_a[j]
            v = _at(pad, ox, oy, c0, s0, rotated, res, h, w, sx + c * relx - s * rely, sy + s * relx + c * rely)
            if not v > thr[k]:
                none_near = False
                break
        out[k] = none_near
    return out


def explained_turned(field: DistanceField, points: np.ndarray, sensor_xy: np.ndarray, angles: np.ndarray,
                     u: np.ndarray, along: np.ndarray, thr: np.ndarray) -> np.ndarray:
    """For each of ``points`` (K, 2): is it still off the map (by more than ``thr``) turned about
    the sensor by every one of ``angles``, or free all along its beam (``points + along * u``,
    ``u`` its beam's unit vector)? See :func:`robotnav.perception.explain.unexplained`."""
    pts = np.asarray(points, dtype=float)
    pad, ox, oy, c, s, rotated, res, h, w = _geometry(field)
    return _explained_turned(pad, ox, oy, c, s, rotated, res, h, w, np.ascontiguousarray(pts[:, 0]),
                             np.ascontiguousarray(pts[:, 1]), float(sensor_xy[0]), float(sensor_xy[1]),
                             np.cos(angles), np.sin(angles), np.ascontiguousarray(u[:, 0]),
                             np.ascontiguousarray(u[:, 1]), np.asarray(along, dtype=float),
                             np.asarray(thr, dtype=float))


@kernel
def _label8(raster):
    """Labels (1, 2, ...) of the 8-connected components of ``raster``, numbered in the order of
    their first cell in row-major order (as ``scipy.ndimage.label`` numbers them); their count."""
    ny, nx = raster.shape
    labels = np.zeros((ny, nx), dtype=np.int64)
    stack = np.empty(ny * nx, dtype=np.int64)
    nl = 0
    for y in range(ny):
        for x in range(nx):
            if not raster[y, x] or labels[y, x]:
                continue
            nl += 1
            labels[y, x] = nl
            top = 0
            stack[top] = y * nx + x
            top += 1
            while top:
                top -= 1
                cy, cx = divmod(stack[top], nx)
                for yy in range(max(cy - 1, 0), min(cy + 2, ny)):
                    for xx in range(max(cx - 1, 0), min(cx + 2, nx)):
                        if raster[yy, xx] and not labels[yy, xx]:
                            labels[yy, xx] = nl
                            stack[top] = yy * nx + xx
                            top += 1
    return labels, nl


@kernel
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@kernel
def clusters(points, unexplained, sx, sy, angle_increment, link_m, min_points, dt, d_map, use_d_map,
             relief_m, relief_slope, clip_window_beams, clip_margin_m, clip_margin_per_m):
    """The arithmetic of :func:`robotnav.perception.clusters.find_clusters` (see its module doc),
    for at least one unexplained point: per kept component (in label order) its centre (K, 2),
    radius, point count, centroid (K, 2), mean ``dt``, range, line of sight (K, 2) and whether it
    is clipped; and the counts of components dropped as attached to the map and as too small."""
    n = points.shape[0]
    cell = 0.5 * link_m
    lox, loy, hix, hiy = np.inf, np.inf, -np.inf, -np.inf
    for i in range(n):
        if unexplained[i]:
            lox, loy = min(lox, points[i, 0]), min(loy, points[i, 1])
            hix, hiy = max(hix, points[i, 0]), max(hiy, points[i, 1])
    lox, loy = lox - 2.5 * cell, loy - 2.5 * cell
    hix, hiy = hix + 2.5 * cell, hiy + 2.5 * cell
    # rasterise the points of the box on cells of link / 2, each grown one cell toward +y and +x
    cx = np.full(n, -1, dtype=np.int64)
    cy = np.full(n, -1, dtype=np.int64)
    mx, my = 0, 0
    for i in range(n):
        qx, qy = points[i, 0], points[i, 1]  # not x, y: the loops below index with those (pycc types
        if qx >= lox and qy >= loy and qx <= hix and qy <= hiy:  # a name once, JIT per definition)
            cx[i] = int(math.floor((qx - lox) / cell))
            cy[i] = int(math.floor((qy - loy) / cell))
            mx, my = max(mx, cx[i]), max(my, cy[i])
    raster = np.zeros((my + 2, mx + 2), dtype=np.bool_)
    for i in range(n):
        if cx[i] >= 0:
            raster[cy[i], cx[i]] = True
    for y in range(my + 1, 0, -1):
        for x in range(mx + 2):
            raster[y, x] |= raster[y - 1, x]
    for x in range(mx + 1, 0, -1):
        for y in range(my + 2):
            raster[y, x] |= raster[y, x - 1]
    labels, nl = _label8(raster)
    lab = np.zeros(n, dtype=np.int64)
    attached = np.zeros(nl + 1, dtype=np.bool_)
    count = np.zeros(nl + 1, dtype=np.int64)
    for i in range(n):
        if cx[i] >= 0:
            lab[i] = labels[cy[i], cx[i]]
            if unexplained[i]:
                count[lab[i]] += 1
            else:
                attached[lab[i]] = True
    if use_d_map:
        any_attached = False
        for j in range(nl + 1):
            any_attached = any_attached or attached[j]
        if any_attached:  # a component that stands up off the map is not a displaced wall
            dmin, dmax = np.full(nl + 1, np.inf), np.full(nl + 1, -np.inf)
            bx0, by0 = np.full(nl + 1, np.inf), np.full(nl + 1, np.inf)
            bx1, by1 = np.full(nl + 1, -np.inf), np.full(nl + 1, -np.inf)
            for i in range(n):
                if unexplained[i]:
                    j = lab[i]
                    dmin[j], dmax[j] = min(dmin[j], d_map[i]), max(dmax[j], d_map[i])
                    bx0[j], by0[j] = min(bx0[j], points[i, 0]), min(by0[j], points[i, 1])
                    bx1[j], by1[j] = max(bx1[j], points[i, 0]), max(by1[j], points[i, 1])
            for j in range(nl + 1):
                if count[j]:
                    span = dmax[j] - dmin[j]
                    diag = math.hypot(bx1[j] - bx0[j], by1[j] - by0[j])
                    if span >= relief_m and span >= relief_slope * max(diag, 1e-6):
                        attached[j] = False
    n_attached, n_small = 0, 0
    keep = np.zeros(nl + 1, dtype=np.bool_)
    for j in range(nl + 1):
        if count[j] > 0:
            if attached[j]:
                n_attached += 1
            elif count[j] >= min_points:
                keep[j] = True
            else:
                n_small += 1
    ids = np.flatnonzero(keep)
    k = ids.size
    slot = np.full(nl + 1, -1, dtype=np.int64)
    for a in range(k):
        slot[ids[a]] = a
    sumx, sumy, sumt = np.zeros(k), np.zeros(k), np.zeros(k)
    for i in range(n):
        if unexplained[i] and slot[lab[i]] >= 0:
            a = slot[lab[i]]
            sumx[a] += points[i, 0]
            sumy[a] += points[i, 1]
            sumt[a] += dt[i]
    centroid, u = np.empty((k, 2)), np.empty((k, 2))
    dist, mdt = np.empty(k), np.empty(k)
    for a in range(k):
        c = max(count[ids[a]], 1)
        centroid[a, 0], centroid[a, 1] = sumx[a] / c, sumy[a] / c
        lx, ly = centroid[a, 0] - sx, centroid[a, 1] - sy
        dist[a] = max(math.hypot(lx, ly), 1e-6)
        u[a, 0], u[a, 1] = lx / dist[a], ly / dist[a]
        mdt[a] = sumt[a] / c
    # extent across the line of sight, and the arc of bearings and nearest range of the members
    pmax, pmin = np.full(k, -np.inf), np.full(k, np.inf)
    amax, amin, rmin = np.full(k, -np.inf), np.full(k, np.inf), np.full(k, np.inf)
    bearing = np.empty(k)
    for a in range(k):
        bearing[a] = math.atan2(u[a, 1], u[a, 0])
    for i in range(n):
        if unexplained[i] and slot[lab[i]] >= 0:
            a = slot[lab[i]]
            p = (points[i, 0] - centroid[a, 0]) * -u[a, 1] + (points[i, 1] - centroid[a, 1]) * u[a, 0]
            pmax[a], pmin[a] = max(pmax[a], p), min(pmin[a], p)
            rx, ry = points[i, 0] - sx, points[i, 1] - sy
            rel = _wrap(math.atan2(ry, rx) - bearing[a])
            amax[a], amin[a] = max(amax[a], rel), min(amin[a], rel)
            rmin[a] = min(rmin[a], math.hypot(rx, ry))
    radius = np.empty(k)
    centre = np.empty((k, 2))
    for a in range(k):
        radius[a] = 0.5 * ((pmax[a] - pmin[a]) + dist[a] * angle_increment)
        f = radius[a] * (math.pi / 4)
        centre[a, 0], centre[a, 1] = centroid[a, 0] + u[a, 0] * f, centroid[a, 1] + u[a, 1] * f
    # clipped: a closer return just beyond either end of its arc of bearings
    clipped = np.zeros(k, dtype=np.bool_)
    w = clip_window_beams * angle_increment
    for i in range(n):
        rx, ry = points[i, 0] - sx, points[i, 1] - sy
        r = math.hypot(rx, ry)
        b = math.atan2(ry, rx)
        for a in range(k):
            if clipped[a] or not r < rmin[a] - (clip_margin_m + clip_margin_per_m * rmin[a]):
                continue
            d = _wrap(b - bearing[a])
            if (d > amax[a] and d <= amax[a] + w) or (d < amin[a] and d >= amin[a] - w):
                clipped[a] = True
    cnt = np.empty(k, dtype=np.int64)
    for a in range(k):
        cnt[a] = count[ids[a]]
    return centre, radius, cnt, centroid, mdt, dist, u, clipped, n_attached, n_small


@kernel
def layer_update(L, occ_before, n, res, g0x, g0y, decay, pts, mark, sx, sy, ba, br, order, max_gap, clear_margin,
                 hit_log_odds, miss_log_odds, max_log_odds, occupied_log_odds):
    """One scan into the local layer's flat log-odds ``L`` (``n x n``, lattice index of cell 0
    ``g0x, g0y``; in place; see :mod:`robotnav.perception.local_layer`): decay by the factor
    ``decay``, clear the cells holding evidence that lie on a beam short of its endpoint (``ba``,
    ``br``: the beams' bearings and ranges from the sensor, ``order`` sorting ``ba``), mark the
    cells of the ``mark`` endpoints. Returns ``L > occupied_log_odds`` (flat) and whether it
    differs from ``occ_before``."""
    hit = np.zeros(L.size, dtype=np.bool_)
    for i in range(pts.shape[0]):
        if mark[i]:
            ix = int(math.floor(pts[i, 0] / res)) - g0x
            iy = int(math.floor(pts[i, 1] / res)) - g0y
            if ix >= 0 and iy >= 0 and ix < n and iy < n:
                hit[iy * n + ix] = True
    m = ba.size
    # bearings padded by one beam each side so every cell has a neighbour below and above
    A = np.empty(m + 2)
    R = np.empty(m + 2)
    if m:
        for j in range(m):
            A[j + 1] = ba[order[j]]
            R[j + 1] = br[order[j]]
        A[0], R[0] = A[m] - 2 * math.pi, R[m]
        A[m + 1], R[m + 1] = A[1] + 2 * math.pi, R[1]
    ox = g0x * res - sx
    oy = g0y * res - sy
    occ = np.empty(L.size, dtype=np.bool_)
    changed = False
    # one pass, each cell on its own: decay, then cleared if a beam passed it short of its
    # endpoint (cells holding evidence and not hit), then the hit, then the threshold
    for c in range(L.size):
        v = L[c]
        if decay != 1.0:
            v *= decay
        if hit[c]:
            v = min(v + hit_log_odds, max_log_odds)
        elif m and v > 0.0:
            iy, ix = divmod(c, n)
            cx = (ix + 0.5) * res + ox
            cy = (iy + 0.5) * res + oy
            ca = math.atan2(cy, cx)
            cr = math.hypot(cx, cy)
            lo_i, hi_i = 0, m + 2  # searchsorted(A, ca), left
            while lo_i < hi_i:
                mid = (lo_i + hi_i) // 2
                if A[mid] < ca:
                    lo_i = mid + 1
                else:
                    hi_i = mid
            k = min(max(lo_i, 1), m + 1)
            d_lo = ca - A[k - 1]
            d_hi = A[k] - ca
            if d_lo < d_hi:
                rng, gap = R[k - 1], d_lo
            else:
                rng, gap = R[k], d_hi
            if gap <= max_gap and cr < rng - clear_margin:
                v = max(v - miss_log_odds, 0.0)
        L[c] = v
        o = v > occupied_log_odds
        occ[c] = o
        changed = changed or o != occ_before[c]
    return occ, changed


def warm_up() -> None:
    """Compile (or load from the cache) before the first scan needs it."""
    from robotnav.core.types import Pose2D

    field = DistanceField(np.ones((3, 3)), 0.1, Pose2D())
    pts = np.full((2, 2), 0.15)
    distance_at(field, pts)
    explained_turned(field, pts, np.zeros(2), np.array([0.01, -0.01]), np.ones((2, 2)), np.array([0.1]),
                     np.zeros(2))
    z = np.zeros(2)
    clusters(pts, np.ones(2, dtype=bool), 0.0, 0.0, 0.01, 0.15, 1, z, z, True, 0.2, 0.4, 3.5, 0.1, 0.02)
    union_at(*_geometry(field), np.array([1]), np.array([1]), pts)
    o = np.ones(2)
    i2 = np.arange(2)
    for wz in (0.5, 0.0):
        scan_points(o, o, z, i2, z, o, z, 0.1, 0.0, 1.0, 0.0, 0.2, 0.0, wz, 0.0, 0.0, 1.0, 0.0,
                    *_geometry(field), 0.2, 0.1, 0.02, 4.0)
    L = np.ones(16)
    layer_update(L, L > 0.5, 4, 0.05, 0, 0, 0.9, pts, np.ones(2, dtype=bool), 0.0, 0.0, z, z,
                 np.arange(2), 0.03, 0.1, 0.85, 0.5, 2.0, 0.6)
