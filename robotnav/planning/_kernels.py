"""The planners' inner loops, compiled with numba (``cache=True``: compiled once per machine).

All coordinates here are *cell coordinates*: float (fx, fy) with the centre of cell (ix, iy) at
(ix + 0.5, iy + 0.5); node index ``iy * nx + ix``. Distances are in cells. The callers convert
from and to the map frame.

The clearance function is the bilinear interpolation of a padded distance array (zeros around
the map), exactly like :meth:`robotnav.maps.grid.DistanceField.distance_at`. Its data differ by
at most one cell between neighbours, so it is sqrt(2)-Lipschitz: a segment is free when every
sample, ``delta`` apart at most, reads more than ``thr = r + sqrt(2) * delta / 2``; samples are
placed by sphere tracing (the step is the larger of ``delta`` and the safe distance
``(value - thr) / sqrt(2)``), so long free segments cost a few samples.

The loops release the GIL (``nogil``), so a planner running in a worker thread does not hold up
the control loop. With ``NUMBA_DISABLE_JIT=1`` they run as plain Python (the benchmark times that).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

SQRT2 = math.sqrt(2.0)
# the 8 motion directions: 4 axis moves first, then the diagonals
DIRS_X = np.array([1, 0, -1, 0, 1, -1, -1, 1], dtype=np.int64)
DIRS_Y = np.array([0, 1, 0, -1, 1, 1, -1, -1], dtype=np.int64)


# ---------------------------------------------------------------------------------- heap
@njit(cache=True, nogil=True)
def _less(fk, hk, a, b):
    return fk[a] < fk[b] or (fk[a] == fk[b] and hk[a] < hk[b])


@njit(cache=True, nogil=True)
def _sift_up(heap, pos, fk, hk, i):
    item = heap[i]
    while i > 0:
        p = (i - 1) >> 1
        q = heap[p]
        if _less(fk, hk, item, q):
            heap[i] = q
            pos[q] = i
            i = p
        else:
            break
    heap[i] = item
    pos[item] = i


@njit(cache=True, nogil=True)
def _sift_down(heap, pos, fk, hk, i, n):
    item = heap[i]
    while True:
        left = 2 * i + 1
        if left >= n:
            break
        child = left
        right = left + 1
        if right < n and _less(fk, hk, heap[right], heap[left]):
            child = right
        if _less(fk, hk, heap[child], item):
            heap[i] = heap[child]
            pos[heap[i]] = i
            i = child
        else:
            break
    heap[i] = item
    pos[item] = i


@njit(cache=True, nogil=True)
def _push_or_decrease(heap, pos, fk, hk, n, item):
    """Insert ``item`` (its keys already set) or restore order after its key decreased."""
    if pos[item] < 0:
        heap[n] = item
        pos[item] = n
        _sift_up(heap, pos, fk, hk, n)
        return n + 1
    _sift_up(heap, pos, fk, hk, pos[item])
    return n


@njit(cache=True, nogil=True)
def _pop(heap, pos, fk, hk, n):
    top = heap[0]
    n -= 1
    if n > 0:
        heap[0] = heap[n]
        pos[heap[0]] = 0
        _sift_down(heap, pos, fk, hk, 0, n)
    pos[top] = -2  # popped
    return top, n


@njit(cache=True, nogil=True)
def _trace(parent, node):
    count = 0
    k = node
    while k >= 0:
        count += 1
        k = parent[k]
    out = np.empty(count, dtype=np.int64)
    k = node
    for i in range(count - 1, -1, -1):
        out[i] = k
        k = parent[k]
    return out


# -------------------------------------------------------------------- clearance lookups
@njit(cache=True, nogil=True)
def bilinear(padded, fx, fy):
    """Clearance (cells) at cell coordinates (fx, fy); 0 outside the map."""
    h = padded.shape[0] - 2
    w = padded.shape[1] - 2
    if fx < 0.0 or fy < 0.0 or fx >= w or fy >= h:
        return 0.0
    gx = fx + 0.5
    gy = fy + 0.5
    x0 = int(gx)
    y0 = int(gy)
    tx = gx - x0
    ty = gy - y0
    return (padded[y0, x0] * (1.0 - tx) * (1.0 - ty) + padded[y0, x0 + 1] * tx * (1.0 - ty)
            + padded[y0 + 1, x0] * (1.0 - tx) * ty + padded[y0 + 1, x0 + 1] * tx * ty)


@njit(cache=True, nogil=True)
def segment_free(padded, x0, y0, x1, y1, thr, delta):
    """True when every point of the segment has clearance > thr - sqrt(2) * delta / 2."""
    dx = x1 - x0
    dy = y1 - y0
    length = math.sqrt(dx * dx + dy * dy)
    s = 0.0
    while True:
        t = s / length if length > 0.0 else 1.0
        if t > 1.0:
            t = 1.0
        v = bilinear(padded, x0 + t * dx, y0 + t * dy)
        if not v > thr:  # also catches NaN
            return False
        if t >= 1.0:
            return True
        step = (v - thr) / SQRT2
        if step < delta:
            step = delta
        s += step


@njit(cache=True, nogil=True)
def string_pull(px, py, padded, thr, delta):
    """Indices of the points kept by greedy line-of-sight shortcuts (first and last included).

    Consecutive input points are assumed connected; from each kept point the walk extends the
    shortcut while the segment to the next point is free.
    """
    n = px.shape[0]
    keep = np.empty(n, dtype=np.int64)
    m = 0
    keep[m] = 0
    m += 1
    i = 0
    while i < n - 1:
        j = i + 1
        while j + 1 < n and segment_free(padded, px[i], py[i], px[j + 1], py[j + 1], thr, delta):
            j += 1
        keep[m] = j
        m += 1
        i = j
    return keep[:m]


@njit(cache=True, nogil=True)
def polylines_free(px, py, starts, padded, thr, delta):
    """For each polyline ``s`` (points ``starts[s]:starts[s+1]``): are all its chords free?"""
    ns = starts.shape[0] - 1
    ok = np.ones(ns, dtype=np.bool_)
    for s in range(ns):
        for i in range(starts[s], starts[s + 1] - 1):
            if not segment_free(padded, px[i], py[i], px[i + 1], py[i + 1], thr, delta):
                ok[s] = False
                break
    return ok


# ------------------------------------------------------------------- traditional A*
@njit(cache=True, nogil=True)
def grid_astar(free, sx, sy, tx, ty, ndir):
    """A* on the grid graph: ``ndir`` 4 or 8 neighbours, Euclidean heuristic (eq. 2).

    ``free[iy, ix]`` marks cells the robot's centre may occupy. A diagonal move needs both cells
    beside it free (no corner cutting). Returns (node indices start..goal, or empty; expanded
    nodes; cost in cells, inf when there is no path).
    """
    ny, nx = free.shape
    n_nodes = nx * ny
    g = np.full(n_nodes, np.inf)
    parent = np.full(n_nodes, -1, dtype=np.int64)
    fk = np.empty(n_nodes)
    hk = np.empty(n_nodes)
    pos = np.full(n_nodes, -1, dtype=np.int64)
    heap = np.empty(n_nodes, dtype=np.int64)
    start = sy * nx + sx
    goal = ty * nx + tx
    h0 = math.hypot(sx - tx, sy - ty)
    g[start] = 0.0
    fk[start] = h0
    hk[start] = h0
    n = _push_or_decrease(heap, pos, fk, hk, 0, start)
    expanded = 0
    found = False
    while n > 0:
        cur, n = _pop(heap, pos, fk, hk, n)
        if cur == goal:
            found = True
            break
        expanded += 1
        cx = cur % nx
        cy = cur // nx
        gc = g[cur]
        for k in range(ndir):
            dx = DIRS_X[k]
            dy = DIRS_Y[k]
            x = cx + dx
            y = cy + dy
            if x < 0 or y < 0 or x >= nx or y >= ny or free[y, x] == 0:
                continue
            if k >= 4 and (free[cy, x] == 0 or free[y, cx] == 0):
                continue
            nb = y * nx + x
            if pos[nb] == -2:
                continue
            ng = gc + (SQRT2 if k >= 4 else 1.0)
            if ng < g[nb]:
                g[nb] = ng
                parent[nb] = cur
                hh = math.hypot(x - tx, y - ty)
                fk[nb] = ng + hh
                hk[nb] = hh
                n = _push_or_decrease(heap, pos, fk, hk, n, nb)
    if not found:
        return np.empty(0, dtype=np.int64), expanded, np.inf
    return _trace(parent, goal), expanded, g[goal]


# --------------------------------------------------------------- improved A* (eqs. 3-4)
@njit(cache=True, nogil=True)
def step_length(x1, x2, d, l_min, l_max, k1, k2, c):
    """Adaptive step (eqs. 3-4): f = 1/(k1 x1 + k2 x2 + c) if d = 0 else 1;
    l = f l_max if d = 0 else f l_min; clamped to [l_min, l_max]."""
    if d == 0:
        ll = l_max / (k1 * x1 + k2 * x2 + c)
    else:
        ll = l_min
    if ll < l_min:
        ll = l_min
    if ll > l_max:
        ll = l_max
    return ll


@njit(cache=True, nogil=True)
def _box_sum(integral, x0, x1, y0, y1):
    ny = integral.shape[0] - 1
    nx = integral.shape[1] - 1
    if x0 < 0:
        x0 = 0
    if y0 < 0:
        y0 = 0
    if x1 > nx - 1:
        x1 = nx - 1
    if y1 > ny - 1:
        y1 = ny - 1
    if x0 > x1 or y0 > y1:
        return 0
    return (integral[y1 + 1, x1 + 1] - integral[y0, x1 + 1]
            - integral[y1 + 1, x0] + integral[y0, x0])


@njit(cache=True, nogil=True)
def zone_boxes(ndir, near_c, far_c):
    """Cell-index offsets (x0, x1, y0, y1) of the near and far zone of each direction.

    The near zone of direction u is the square of side ``near`` centred ``near / 2`` ahead of the
    node along u; the far zone the square of side ``far - near`` centred ``(near + far) / 2``
    ahead. Returned as an array (ndir, 2, 4) of offsets from the node's cell.
    """
    out = np.zeros((ndir, 2, 4), dtype=np.int64)
    for k in range(ndir):
        norm = SQRT2 if k >= 4 else 1.0
        ux = DIRS_X[k] / norm
        uy = DIRS_Y[k] / norm
        for z in range(2):
            if z == 0:
                dist = near_c / 2.0
                half = near_c / 2.0
            else:
                dist = (near_c + far_c) / 2.0
                half = (far_c - near_c) / 2.0
            # box in float coordinates relative to the node's cell corner (centre at 0.5, 0.5)
            cxf = 0.5 + ux * dist
            cyf = 0.5 + uy * dist
            out[k, z, 0] = int(math.ceil(cxf - half - 0.5))
            out[k, z, 1] = int(math.floor(cxf + half - 0.5))
            out[k, z, 2] = int(math.ceil(cyf - half - 0.5))
            out[k, z, 3] = int(math.floor(cyf + half - 0.5))
    return out


@njit(cache=True, nogil=True)
def _dynamic_in_direction(dyn, px, py, ux, uy, far_c):
    """d of eq. 3: is a dynamic obstacle (x, y, r in cells) within the far zone along u?"""
    half_sector = math.pi / 8.0
    for j in range(dyn.shape[0]):
        vx = dyn[j, 0] - px
        vy = dyn[j, 1] - py
        r = dyn[j, 2]
        dist = math.sqrt(vx * vx + vy * vy)
        if dist - r > far_c:
            continue
        if dist <= r:
            return 1
        cosang = (vx * ux + vy * uy) / dist
        widen = math.asin(min(1.0, r / dist))
        lim = half_sector + widen
        if lim >= math.pi or cosang >= math.cos(lim):
            return 1
    return 0


@njit(cache=True, nogil=True)
def adaptive_astar(free, integral, padded, sx, sy, tfx, tfy, res, lattice, l_min, l_max, k1, k2, c,
                   near_c, far_c, unit_cells, dyn, ndir, thr, delta, connect_c, band_c):
    """Improved A* with the adaptive step of eqs. 3-4 (lengths in cells except l_*, res in m).

    Nodes lie on a lattice of ``lattice`` cells (about l_min) through the start cell. From each
    node, for each of the ``ndir`` directions: x1, x2 = blocked cells in the near and far zones
    divided by ``unit_cells`` (obstacles counted in squares of the minimum step), d from ``dyn``;
    the step l (m) becomes a whole number of lattice units along the direction (at least one).
    Every cell the step passes (and, for a diagonal, the two cells beside each move) must be
    free; a step that would enter an obstacle is shortened to the last whole lattice unit before
    it. Near the inflated boundary (clearance below ``band_c``, a band wider than the lattice)
    cells are nodes too: there the search also takes one-cell steps (to band cells or lattice
    nodes), so it threads passages narrower than the lattice and follows walls closely; off the
    band, only lattice nodes exist. A node within ``connect_c`` of the goal point (tfx, tfy) with a free segment to it links
    to the goal.

    Returns (node indices from the start, the last being ``nx * ny`` = the goal point, or empty;
    expanded nodes).
    """
    ny, nx = free.shape
    n_nodes = nx * ny
    goal = n_nodes
    size = n_nodes + 1
    g = np.full(size, np.inf)
    parent = np.full(size, -1, dtype=np.int64)
    fk = np.empty(size)
    hk = np.empty(size)
    pos = np.full(size, -1, dtype=np.int64)
    heap = np.empty(size, dtype=np.int64)
    boxes = zone_boxes(ndir, near_c, far_c)
    start = sy * nx + sx
    h0 = math.hypot(sx + 0.5 - tfx, sy + 0.5 - tfy)
    g[start] = 0.0
    fk[start] = h0
    hk[start] = h0
    n = _push_or_decrease(heap, pos, fk, hk, 0, start)
    expanded = 0
    found = False
    while n > 0:
        cur, n = _pop(heap, pos, fk, hk, n)
        if cur == goal:
            found = True
            break
        expanded += 1
        cx = cur % nx
        cy = cur // nx
        pxf = cx + 0.5
        pyf = cy + 0.5
        gc = g[cur]
        in_band = padded[cy + 1, cx + 1] < band_c
        # link to the goal point
        dg = math.hypot(pxf - tfx, pyf - tfy)
        if dg <= connect_c and pos[goal] != -2 and gc + dg < g[goal]:
            if segment_free(padded, pxf, pyf, tfx, tfy, thr, delta):
                g[goal] = gc + dg
                parent[goal] = cur
                fk[goal] = gc + dg
                hk[goal] = 0.0
                n = _push_or_decrease(heap, pos, fk, hk, n, goal)
        on_lattice = (cx - sx) % lattice == 0 and (cy - sy) % lattice == 0
        for k in range(ndir):
            dx = DIRS_X[k]
            dy = DIRS_Y[k]
            norm = SQRT2 if k >= 4 else 1.0
            units = 0
            if on_lattice:
                x1 = _box_sum(integral, cx + boxes[k, 0, 0], cx + boxes[k, 0, 1],
                              cy + boxes[k, 0, 2], cy + boxes[k, 0, 3]) / unit_cells
                x2 = _box_sum(integral, cx + boxes[k, 1, 0], cx + boxes[k, 1, 1],
                              cy + boxes[k, 1, 2], cy + boxes[k, 1, 3]) / unit_cells
                d = 0
                if dyn.shape[0] > 0:
                    d = _dynamic_in_direction(dyn, pxf, pyf, dx / norm, dy / norm, far_c)
                ll = step_length(x1, x2, d, l_min, l_max, k1, k2, c)
                units = int(ll / (res * lattice * norm) + 0.5)
                if units < 1:
                    units = 1
            ok = 0
            for m in range(1, max(units * lattice, 1) + 1):
                x = cx + dx * m
                y = cy + dy * m
                if x < 0 or y < 0 or x >= nx or y >= ny or free[y, x] == 0:
                    break
                if k >= 4 and (free[y - dy, x] == 0 or free[y, x - dx] == 0):
                    break
                ok = m
            # lattice nodes: the adaptive step in whole lattice units; nodes in the boundary band
            # also take one-cell steps that stay in the band or land on the lattice
            lat_ok = (ok // lattice) * lattice if on_lattice else 0
            for trial in range(2):
                if trial == 0:
                    mv = lat_ok
                else:
                    mv = 1 if (in_band and ok >= 1 and lat_ok != 1) else 0
                if mv == 0:
                    continue
                x = cx + dx * mv
                y = cy + dy * mv
                if mv == 1 and not (padded[y + 1, x + 1] < band_c
                                    or ((x - sx) % lattice == 0 and (y - sy) % lattice == 0)):
                    continue
                nb = y * nx + x
                if pos[nb] == -2:
                    continue
                ng = gc + mv * norm
                if ng < g[nb]:
                    g[nb] = ng
                    parent[nb] = cur
                    hh = math.hypot(x + 0.5 - tfx, y + 0.5 - tfy)
                    fk[nb] = ng + hh
                    hk[nb] = hh
                    n = _push_or_decrease(heap, pos, fk, hk, n, nb)
    if not found:
        return np.empty(0, dtype=np.int64), expanded
    return _trace(parent, goal), expanded


# ------------------------------------------------------------------ key-point corners
@njit(cache=True, nogil=True)
def merge_corners(px, py, padded, thr, delta, max_gap, max_turn):
    """Merge pairs of neighbouring key points that turn the same way into one corner.

    For consecutive points a, b, c, e where the path turns the same way at b and c, with b and c
    at most ``max_gap`` apart: X = the intersection of the lines a->b and e->c (ahead of b, before
    c, at most ``max_gap`` beyond them). b and c are replaced by X when a->X and X->e are free and
    the turn from a->b to c->e is below ``max_turn``. Repeats while anything merges (left to
    right, a stack). Returns the new points (x, y arrays).
    """
    n = px.shape[0]
    ox = np.empty(n)
    oy = np.empty(n)
    m = 0
    cos_max = math.cos(max_turn)
    for i in range(n):
        ox[m] = px[i]
        oy[m] = py[i]
        m += 1
        while m >= 4:
            ax, ay = ox[m - 4], oy[m - 4]
            bx, by = ox[m - 3], oy[m - 3]
            cx, cy = ox[m - 2], oy[m - 2]
            ex, ey = ox[m - 1], oy[m - 1]
            l0 = math.hypot(bx - ax, by - ay)
            l1 = math.hypot(cx - bx, cy - by)
            l2 = math.hypot(ex - cx, ey - cy)
            if l0 <= 0.0 or l1 <= 0.0 or l2 <= 0.0 or l1 > max_gap:
                break
            u0x, u0y = (bx - ax) / l0, (by - ay) / l0
            u1x, u1y = (cx - bx) / l1, (cy - by) / l1
            u2x, u2y = (ex - cx) / l2, (ey - cy) / l2
            t1 = u0x * u1y - u0y * u1x
            t2 = u1x * u2y - u1y * u2x
            if t1 * t2 <= 0.0 or u0x * u2x + u0y * u2y <= cos_max:
                break
            det = u0x * u2y - u0y * u2x
            if abs(det) < 1e-9:
                break
            wx, wy = ex - ax, ey - ay
            s = (wx * u2y - wy * u2x) / det
            t = (u0x * wy - u0y * wx) / det
            if s < l0 or t < l2 or s - l0 > max_gap or t - l2 > max_gap:
                break
            xx = ax + s * u0x
            xy = ay + s * u0y
            if not (segment_free(padded, ax, ay, xx, xy, thr, delta)
                    and segment_free(padded, xx, xy, ex, ey, thr, delta)):
                break
            ox[m - 3] = xx
            oy[m - 3] = xy
            ox[m - 2] = ex
            oy[m - 2] = ey
            m -= 1
    return ox[:m].copy(), oy[:m].copy()
