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

from robotnav.core.compiled import kernel

SQRT2 = math.sqrt(2.0)
# the 8 motion directions: 4 axis moves first, then the diagonals
DIRS_X = np.array([1, 0, -1, 0, 1, -1, -1, 1], dtype=np.int64)
DIRS_Y = np.array([0, 1, 0, -1, 1, 1, -1, -1], dtype=np.int64)


# ---------------------------------------------------------------------------------- heap
@kernel
def _less(fk, hk, a, b):
    return fk[a] < fk[b] or (fk[a] == fk[b] and hk[a] < hk[b])


@kernel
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


@kernel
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


@kernel
def _push_or_decrease(heap, pos, fk, hk, n, item):
    """Insert ``item`` (its keys already set) or restore order after its key decreased."""
    if pos[item] < 0:
        heap[n] = item
        pos[item] = n
        _sift_up(heap, pos, fk, hk, n)
        return n + 1
    _sift_up(heap, pos, fk, hk, pos[item])
    return n


@kernel
def _pop(heap, pos, fk, hk, n):
    top = heap[0]
    n -= 1
    if n > 0:
        heap[0] = heap[n]
        pos[heap[0]] = 0
        _sift_down(heap, pos, fk, hk, 0, n)
    pos[top] = -2  # popped
    return top, n


@kernel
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
@kernel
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


@kernel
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


@kernel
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


@kernel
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
@kernel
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
@kernel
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


@kernel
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


@kernel
def _zone_count(integral, cx, cy, half):
    """Blocked cells whose centres lie in the axis-aligned square of half side ``half`` centred
    at (cx, cy) (cell coordinates)."""
    return _box_sum(integral, int(math.ceil(cx - half - 0.5)), int(math.floor(cx + half - 0.5)),
                    int(math.ceil(cy - half - 0.5)), int(math.floor(cy + half - 0.5)))


@kernel
def zone_counts(integral, px, py, ux, uy, near_c, far_c):
    """(blocked cells in the near zone, in the far zone) ahead of (px, py) along the unit vector u.

    The near zone is the square of side ``near`` centred ``near / 2`` ahead of the point along u;
    the far zone the square of side ``far - near`` centred ``(near + far) / 2`` ahead (squares
    aligned with the map, so an integral image counts them in O(1))."""
    dn = near_c / 2.0
    df = (near_c + far_c) / 2.0
    a = _zone_count(integral, px + ux * dn, py + uy * dn, near_c / 2.0)
    b = _zone_count(integral, px + ux * df, py + uy * df, (far_c - near_c) / 2.0)
    return a, b


@kernel
def zone_boxes(hx, hy, nhead, near_c, far_c):
    """Cell-index ranges (x0, x1, y0, y1) of the near and far zone of each of the first ``nhead``
    headings (hx, hy), as offsets from the cell of a point at its centre: (nhead, 2, 4)."""
    out = np.zeros((nhead, 2, 4), dtype=np.int64)
    for k in range(nhead):
        for z in range(2):
            if z == 0:
                dist = near_c / 2.0
                half = near_c / 2.0
            else:
                dist = (near_c + far_c) / 2.0
                half = (far_c - near_c) / 2.0
            cx = 0.5 + hx[k] * dist
            cy = 0.5 + hy[k] * dist
            out[k, z, 0] = int(math.ceil(cx - half - 0.5))
            out[k, z, 1] = int(math.floor(cx + half - 0.5))
            out[k, z, 2] = int(math.ceil(cy - half - 0.5))
            out[k, z, 3] = int(math.floor(cy + half - 0.5))
    return out


@kernel
def _dynamic_in_direction(dyn, px, py, ux, uy, far_c, half_sector):
    """d of eq. 3: is a dynamic obstacle (x, y, r in cells) within the far zone along u, inside
    the sector of half angle ``half_sector`` (widened by the obstacle's angular radius)?"""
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


@kernel
def _square(x, y, w_c, h_c, key_c, kx_n):
    """Index of the search square holding the point (x, y) (cells), or -1 outside the map."""
    if not (0.0 <= x < w_c and 0.0 <= y < h_c):
        return -1
    return int(y / key_c) * kx_n + int(x / key_c)


@kernel
def _step_free(padded, px, py, vp, x, y, length, thr, delta):
    """segment_free from p (clearance ``vp`` there) to (x, y), ``length`` apart, with two cheap
    exits first: the end point's clearance, and the Lipschitz bound from both ends (every point
    of the segment is within length / 2 of an end)."""
    vq = bilinear(padded, x, y)
    if not vq > thr:
        return False
    if min(vp, vq) - SQRT2 * length / 2.0 > thr:
        return True
    return segment_free(padded, px, py, x, y, thr, delta)


@kernel
def adaptive_astar(integral, padded, sfx, sfy, tfx, tfy, l_min, l_max, k1, k2, c,
                   near_c, far_c, unit_cells, dyn, nhead, thr, delta, key_c):
    """Improved A* with the adaptive step of eqs. 3-4, any-angle successors (all lengths in cells).

    The search's nodes are points, not cells: it starts at the start point (sfx, sfy) itself.
    From a node p it tries ``nhead`` headings evenly spaced from the +x axis, plus the heading
    straight at the goal point (tfx, tfy). On each heading u: x1, x2 = blocked cells in the near
    and far zones ahead (:func:`zone_counts`, placed from the centre of the node's cell, so that
    the fixed headings' zones are precomputed offsets) divided by ``unit_cells`` (obstacles counted in
    squares of the minimum step); d = 1 when a dynamic obstacle of ``dyn`` lies within the far
    zone in that heading's sector; l from eqs. 3-4 within [l_min, l_max] (:func:`step_length`).
    The successor is p + l u when that whole segment is free (clearance > ``thr`` along it, see
    :func:`segment_free`), else p + l_min u when that one is, else none: every step is in
    [l_min, l_max]. A node within l_max of the goal point with a free segment to it links to the
    goal (that last step may be shorter than l_min).

    Duplicate detection is by square: a successor is keyed by the square of side ``key_c`` it
    lands in (l_min / sqrt(2): a step of l_min always leaves its square); a square holds the
    best point found for it so far, and once expanded (closed) later arrivals in it are dropped
    (as in hybrid A*); of two points in one square the one with the lower f = g + h is kept.
    Cost: path length; heuristic: Euclidean distance (eq. 2).

    Returns (x, y of the path's points from the start point to the goal point, or empty arrays;
    expanded nodes).
    """
    w_c = float(padded.shape[1] - 2)
    h_c = float(padded.shape[0] - 2)
    kx_n = int(math.ceil(w_c / key_c)) + 1
    ky_n = int(math.ceil(h_c / key_c)) + 1
    n_nodes = kx_n * ky_n
    goal = n_nodes
    size = n_nodes + 1
    g = np.full(size, np.inf)
    parent = np.full(size, -1, dtype=np.int64)
    fk = np.full(size, np.inf)
    hk = np.empty(size)
    qx = np.empty(size)
    qy = np.empty(size)
    pos = np.full(size, -1, dtype=np.int64)
    heap = np.empty(size, dtype=np.int64)
    hx = np.empty(nhead + 1)
    hy = np.empty(nhead + 1)
    for k in range(nhead):
        a = 2.0 * math.pi * k / nhead
        hx[k] = math.cos(a)
        hy[k] = math.sin(a)
    half_sector = math.pi / nhead
    boxes = zone_boxes(hx, hy, nhead, near_c, far_c)
    start = _square(sfx, sfy, w_c, h_c, key_c, kx_n)
    qx[start] = sfx
    qy[start] = sfy
    qx[goal] = tfx
    qy[goal] = tfy
    h0 = math.hypot(sfx - tfx, sfy - tfy)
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
        px = qx[cur]
        py = qy[cur]
        gc = g[cur]
        # every segment from p shorter than this is free (the clearance is sqrt(2)-Lipschitz)
        vp = bilinear(padded, px, py)
        safe = (vp - thr) / SQRT2
        # no static obstacle within the far zone of any heading: x1 = x2 = 0 on every heading
        ix = int(px)
        iy = int(py)
        clear_around = _zone_count(integral, ix + 0.5, iy + 0.5, far_c + 1.0) == 0
        dg = math.hypot(tfx - px, tfy - py)
        if dg <= l_max and pos[goal] != -2 and gc + dg < fk[goal]:
            if dg < safe or _step_free(padded, px, py, vp, tfx, tfy, dg, thr, delta):
                g[goal] = gc + dg
                parent[goal] = cur
                fk[goal] = gc + dg
                hk[goal] = 0.0
                n = _push_or_decrease(heap, pos, fk, hk, n, goal)
        # the heading at the goal, unless it is (nearly) one of the fixed ones or the goal is near
        nk = nhead
        if dg > l_max:
            hx[nhead] = (tfx - px) / dg
            hy[nhead] = (tfy - py) / dg
            a = math.atan2(hy[nhead], hx[nhead]) * nhead / (2.0 * math.pi)
            if abs(a - round(a)) > 1e-6:
                nk = nhead + 1
        for k in range(nk):
            ux = hx[k]
            uy = hy[k]
            cx1 = 0
            cx2 = 0
            if not clear_around:
                if k < nhead:  # the zones' cell ranges are fixed offsets from the node's cell
                    cx1 = _box_sum(integral, ix + boxes[k, 0, 0], ix + boxes[k, 0, 1],
                                   iy + boxes[k, 0, 2], iy + boxes[k, 0, 3])
                    cx2 = _box_sum(integral, ix + boxes[k, 1, 0], ix + boxes[k, 1, 1],
                                   iy + boxes[k, 1, 2], iy + boxes[k, 1, 3])
                else:
                    cx1, cx2 = zone_counts(integral, ix + 0.5, iy + 0.5, ux, uy, near_c, far_c)
            d = 0
            if dyn.shape[0] > 0:
                d = _dynamic_in_direction(dyn, px, py, ux, uy, far_c, half_sector)
            ll = step_length(cx1 / unit_cells, cx2 / unit_cells, d, l_min, l_max, k1, k2, c)
            # where the step of l and the fallback step of l_min land; a step into a closed
            # square, or one that improves nothing, is not worth checking for collisions
            x = px + ux * ll
            y = py + uy * ll
            nb = _square(x, y, w_c, h_c, key_c, kx_n)
            hh = math.hypot(x - tfx, y - tfy)
            use_l = nb >= 0 and nb != cur and pos[nb] != -2 and gc + ll + hh < fk[nb]
            use_m = False
            xm = px + ux * l_min
            ym = py + uy * l_min
            nbm = -1
            hm = 0.0
            if ll > l_min:
                nbm = _square(xm, ym, w_c, h_c, key_c, kx_n)
                hm = math.hypot(xm - tfx, ym - tfy)
                use_m = nbm >= 0 and nbm != cur and pos[nbm] != -2 and gc + l_min + hm < fk[nbm]
            if not (use_l or use_m):
                continue
            if ll < safe or _step_free(padded, px, py, vp, x, y, ll, thr, delta):
                if not use_l:
                    continue  # l is free: no l_min step on this heading
            elif use_m and (l_min < safe or _step_free(padded, px, py, vp, xm, ym, l_min, thr, delta)):
                x, y, nb, ll, hh = xm, ym, nbm, l_min, hm
            else:
                continue
            ng = gc + ll
            g[nb] = ng
            parent[nb] = cur
            qx[nb] = x
            qy[nb] = y
            fk[nb] = ng + hh
            hk[nb] = hh
            n = _push_or_decrease(heap, pos, fk, hk, n, nb)
    if not found:
        return np.empty(0), np.empty(0), expanded
    nodes = _trace(parent, goal)
    return qx[nodes].copy(), qy[nodes].copy(), expanded


# ------------------------------------------------------------------ key-point corners
@kernel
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
