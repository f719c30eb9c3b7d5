"""The costmap's rebuild as compiled kernels (numba, ``cache=True``).

The costmap (static map + local layer) is rebuilt whenever the layer's obstacle cells change, most
scans while people walk about. Each rebuild projected the layer on the map's cells and updated the
static clearance field near the layer (:mod:`robotnav.perception.union_field`): some forty numpy
calls and a windowed EDT, ~0.6 ms on the development machine. The kernels do the same work in a
pass each, with results bit for bit those of the numpy formulation
(``tests/test_perception_costmap_kernels.py``):

- :func:`overlay`: :meth:`robotnav.perception.local_layer.LocalLayer.overlay`'s sub-sampling;
- :func:`union_cells`: the costmap's cells, whether they changed, and the cells the layer adds;
- :func:`union_values`: the static field updated near the extra cells. Its distance transform is
  exact (Felzenszwalb and Huttenlocher's lower envelope of parabolas over integer squared
  distances), so every value is ``resolution * sqrt(integer)``, as ``scipy.ndimage``'s exact EDT
  gives.

With ``NUMBA_DISABLE_JIT=1`` it runs as plain Python.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.compiled import kernel


@kernel
def cover_window(n, res, sres, x0, y0, ny, nx):
    """The map cells (rows ``iy_lo:iy_hi``, columns ``ix_lo:ix_hi``; empty when a bound
    crosses) that an ``n x n`` layer window (resolution ``res``, lower-left corner ``x0, y0``) can
    cover on a map of ``ny x nx`` cells of ``sres``: :func:`overlay` is ``False`` outside them."""
    ix_lo, ix_hi = max(0, int(math.floor(x0 / sres))), min(nx, int(math.ceil((x0 + n * res) / sres)))
    iy_lo, iy_hi = max(0, int(math.floor(y0 / sres))), min(ny, int(math.ceil((y0 + n * res) / sres)))
    return iy_lo, iy_hi, ix_lo, ix_hi


@kernel
def overlay(occ, g0x, g0y, res, sres, x0, y0, ny, nx):
    """``(ny, nx)`` mask of the map cells (resolution ``sres``) covered by a ``True`` cell of the
    layer window ``occ`` (``[iy, ix]``, resolution ``res``, lattice index of cell 0 ``g0x, g0y``,
    lower-left corner ``x0, y0``): a cell is covered if any of its ``k x k`` sub-samples
    (``k = ceil(sres / res)``) falls in such a cell."""
    out = np.zeros((ny, nx), dtype=np.bool_)
    n = occ.shape[0]
    iy_lo, iy_hi, ix_lo, ix_hi = cover_window(n, res, sres, x0, y0, ny, nx)
    if ix_lo >= ix_hi or iy_lo >= iy_hi:
        return out
    k = max(1, int(math.ceil(sres / res - 1e-9)))
    if k == 1 and sres == res:
        # the layer's lattice is the map's, shifted by (g0x, g0y): each map cell's one sub-sample,
        # floor((i + 0.5) * sres / res + 1e-9) = i, falls in layer cell i - g0; so a block copy
        for iy in range(max(iy_lo, g0y), min(iy_hi, g0y + n)):
            for ix in range(max(ix_lo, g0x), min(ix_hi, g0x + n)):
                out[iy, ix] = occ[iy - g0y, ix - g0x]
        return out
    jx = np.empty((ix_hi - ix_lo, k), dtype=np.int64)
    jy = np.empty((iy_hi - iy_lo, k), dtype=np.int64)
    for b in range(k):
        sub = (b + 0.5) / k
        for i in range(ix_lo, ix_hi):
            jx[i - ix_lo, b] = int(math.floor((i + sub) * sres / res + 1e-9)) - g0x
        for i in range(iy_lo, iy_hi):
            jy[i - iy_lo, b] = int(math.floor((i + sub) * sres / res + 1e-9)) - g0y
    for iy in range(iy_lo, iy_hi):
        for ix in range(ix_lo, ix_hi):
            hit = False
            for a in range(k):
                ry = jy[iy - iy_lo, a]
                if ry < 0 or ry >= n:
                    continue
                for b in range(k):
                    rx = jx[ix - ix_lo, b]
                    if rx >= 0 and rx < n and occ[ry, rx]:
                        hit = True
                        break
                if hit:
                    break
            out[iy, ix] = hit
    return out


@kernel
def _envelope_1d(f, out, v, z):
    """``out[q] = min_p (q - p)^2 + f[p]`` over the finite ``f[p]`` (the lower envelope of
    parabolas); ``v``, ``z``: scratch of sizes n and n + 1. All values are integers (exact)."""
    n = f.size
    k = -1
    for q in range(n):
        if f[q] == np.inf:
            continue
        if k < 0:
            k = 0
            v[0] = q
            z[0] = -np.inf
            z[1] = np.inf
            continue
        while True:
            p = v[k]
            s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
            if s <= z[k] and k > 0:
                k -= 1
                continue
            if s <= z[k]:  # k == 0: the new parabola is lower everywhere
                v[0] = q
                z[0] = -np.inf
                z[1] = np.inf
                break
            k += 1
            v[k] = q
            z[k] = s
            z[k + 1] = np.inf
            break
    if k < 0:
        for q in range(n):
            out[q] = np.inf
        return
    j = 0
    for q in range(n):
        while z[j + 1] < q:
            j += 1
        d = q - v[j]
        out[q] = d * d + f[v[j]]


@kernel
def squared_edt(zero):
    """Squared Euclidean distance (in cells, exact) from every cell to the nearest ``True`` cell
    of ``zero`` (``inf`` where there is none)."""
    ny, nx = zero.shape
    g = np.full((ny, nx), np.inf)
    for x in range(nx):  # along columns: distance to the nearest zero cell of the column
        d = np.inf
        for y in range(ny):
            d = 0.0 if zero[y, x] else d + 1.0
            g[y, x] = d
        if d == np.inf:
            continue  # none in this column
        d = np.inf
        for y in range(ny - 1, -1, -1):
            d = 0.0 if zero[y, x] else d + 1.0
            if d < g[y, x]:
                g[y, x] = d
    out = np.empty((ny, nx))
    f = np.empty(nx)
    v = np.empty(nx, dtype=np.int64)
    z = np.empty(nx + 1)
    for y in range(ny):
        for x in range(nx):
            f[x] = g[y, x] * g[y, x]
        _envelope_1d(f, out[y], v, z)
    return out


@kernel(inline="always")
def _near(d0, y, x, y0, y1, x0, x1, inv):
    """Is cell (y, x) nearer (squared, in cells) to the box than its clearance (+ 0.5)?"""
    dy = float(max(max(y0 - y, y - y1), 0))
    dx = float(max(max(x0 - x, x - x1), 0))
    dc = d0[y, x] * inv
    dc *= dc
    dc += 0.5
    return dx * dx + dy * dy < dc


@kernel
def _near_on_line(d0, fixed, lo, hi, row, y0, y1, x0, x1, inv):
    """Whether any cell of row ``fixed`` (``row``; else column ``fixed``), from ``lo`` to ``hi``,
    is :func:`_near` the box."""
    for k in range(lo, hi + 1):
        if _near(d0, fixed, k, y0, y1, x0, x1, inv) if row else _near(d0, k, fixed, y0, y1, x0, x1, inv):
            return True
    return False


@kernel
def union_values(d0, d0_max, extra, y0, y1, x0, x1, res):
    """The clearance values of the static field ``d0`` (largest value ``d0_max``) with the
    ``extra`` cells blocked too (at least one, all within rows ``y0..y1`` and columns ``x0..x1``):
    ``d0`` where the extra cells are no nearer, else the distance to them, computed over the
    window of the cells nearer to the extra cells' bounding box than to a static obstacle (see
    :mod:`robotnav.perception.union_field`)."""
    ny, nx = d0.shape
    reach = int(math.ceil(d0_max / res)) + 1
    r0, r1 = max(y0 - reach, 0), min(y1 + reach, ny - 1)
    c0, c1 = max(x0 - reach, 0), min(x1 + reach, nx - 1)
    # within that band, the cells whose squared distance (cells) to the box is below their squared
    # clearance (+ 0.5: conservative against rounding) may change: their bounding box, found from
    # the band's edges inwards
    inv = 1.0 / res
    wr0, wr1, wc0, wc1 = r1 + 1, r0 - 1, c1 + 1, c0 - 1
    for y in range(r0, r1 + 1):
        if _near_on_line(d0, y, c0, c1, True, y0, y1, x0, x1, inv):
            wr0 = y
            break
    for y in range(r1, wr0 - 1, -1):
        if _near_on_line(d0, y, c0, c1, True, y0, y1, x0, x1, inv):
            wr1 = y
            break
    for x in range(c0, c1 + 1):
        if _near_on_line(d0, x, wr0, wr1, False, y0, y1, x0, x1, inv):
            wc0 = x
            break
    for x in range(c1, wc0 - 1, -1):
        if _near_on_line(d0, x, wr0, wr1, False, y0, y1, x0, x1, inv):
            wc1 = x
            break
    values = d0.copy()
    d2 = squared_edt(extra[wr0:wr1 + 1, wc0:wc1 + 1])
    for y in range(wr0, wr1 + 1):
        for x in range(wc0, wc1 + 1):
            e = d2[y - wr0, x - wc0]
            c = values[y, x] * inv
            if e >= c * c + 1.0:
                continue  # farther by a cell's worth at least: no nearer once rooted
            local = math.sqrt(e) * res
            if local < values[y, x]:
                values[y, x] = local
    return values


@kernel
def union_cells(occupied, covered, blocked, previous, r0, r1, c0, c1):
    """The costmap's cells: ``occ = occupied | covered``; whether ``occ`` differs from
    ``previous``; whether it adds any cell to ``occupied``; the cells it blocks that ``blocked``
    (the static map's blocked cells) does not, and their bounding box ``(y0, y1, x0, x1)``
    (``y1 < y0`` when there are none). Outside rows ``r0:r1`` and columns ``c0:c1`` the caller
    vouches that ``covered`` is ``False`` and ``previous`` is ``occupied`` (the layer's window now
    and the previous costmap's): there ``occ`` is ``occupied``, the same and adding nothing."""
    ny, nx = occupied.shape
    occ = occupied.copy()
    extra = np.zeros((ny, nx), dtype=np.bool_)
    differs, added = False, False
    y0, y1, x0, x1 = ny, -1, nx, -1
    for y in range(max(r0, 0), min(r1, ny)):
        for x in range(max(c0, 0), min(c1, nx)):
            o = occupied[y, x] or covered[y, x]
            occ[y, x] = o
            differs = differs or o != previous[y, x]
            if o and not occupied[y, x]:
                added = True
                if not blocked[y, x]:
                    extra[y, x] = True
                    y0, y1 = min(y0, y), max(y1, y)
                    x0, x1 = min(x0, x), max(x1, x)
    return occ, differs, added, extra, y0, y1, x0, x1


def warm_up() -> None:
    """Compile (or load from the cache) before the first costmap needs it."""
    occ = np.zeros((4, 4), dtype=bool)
    occ[1, 1] = True
    overlay(occ, 0, 0, 0.05, 0.05, 0.0, 0.0, 4, 4)
    d0 = np.ones((4, 4))
    union_values(d0, 1.0, occ, 1, 1, 1, 1, 0.05)
    union_cells(occ, occ, occ, occ, 0, 4, 0, 4)
    cover_window(4, 0.05, 0.05, 0.0, 0.0, 4, 4)
