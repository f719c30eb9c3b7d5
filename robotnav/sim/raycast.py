"""Ray casting: the static grid by sphere tracing plus an exact cell walk, moving shapes exactly.

Static world (:class:`RayCaster`). The solid is the union of the grid's blocked cells (squares)
and everything outside the map. Each beam (a compiled loop, :mod:`numba`, ``cache=True``) takes
*safe steps* while it is far from every wall: for a point anywhere in cell ``c`` the distance to
the nearest blocked square is at least ``D(c) - sqrt(2) * res``, where ``D`` is the Euclidean
distance transform between cell centres. Near a wall (a safe step under one cell) it walks the
grid cells exactly (Amanatides-Woo), so a range is where the beam enters its first blocked cell,
as an exact grid traversal finds it.

Moving shapes: exact ray-circle and ray-box (slab) intersections. :func:`ray_circles` and
:func:`ray_boxes` do them vectorised over beams x shapes with numpy (the readable form the tests
check against brute force); :func:`scan_kernel` does the whole of a simulated scan in one
compiled pass: each beam's origin from the pose history at the beam's own time, the static cast,
and the moving shapes at that time (a shape whose swept bounding circle the beam misses, or meets
beyond the range found so far, costs one ray-circle test).

:func:`reference_ranges` is the slow, obvious reference that the tests and ``robotnav bench
raycast`` compare against: a per-beam, per-cell grid traversal in pure Python.

The first call in a process loads the compiled loops from numba's cache (tens of milliseconds;
a few seconds once per machine to compile): :func:`warm_up` does it on a tiny grid, and every
:class:`RayCaster` calls it when built, so the load is paid at start-up and not in a scan.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from robotnav.core.compiled import kernel
from robotnav.maps.grid import DistanceField, OccupancyGrid

_SQRT2 = math.sqrt(2.0)
_INF = math.inf
_PAD = 2  # blocked cells around the map: outside is solid, and no step leaves the array
# moving shapes as ObstacleSet.packed() gives them: kind, mode, par, first, count, cum, xs, ys
PackedShapes = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                     np.ndarray]


# ------------------------------------------------------------------------------------------------
# compiled loops (all positions in padded-cell units: the map's cell (0, 0) starts at (PAD, PAD))
@kernel
def _trace(blocked, step, w, px, py, dx, dy, limit):
    """Parameter (cells) at which the beam ``p + d t`` enters its first blocked cell; inf past limit."""
    ix = int(px)
    iy = int(py)
    if blocked[iy * w + ix]:
        return 0.0
    sx = 1 if dx > 0.0 else -1
    sy = 1 if dy > 0.0 else -1
    t = 0.0
    while True:
        s = step[iy * w + ix]
        if s >= 1.0:  # far from every wall: a safe step through free space
            t += s
            if t > limit:
                return _INF
            ix = int(px + dx * t)
            iy = int(py + dy * t)
            continue
        # near a wall: enter the next cell across the nearer grid line (ties: the y line)
        if dx > 0.0:
            tx = (ix + 1 - px) / dx
        elif dx < 0.0:
            tx = (ix - px) / dx
        else:
            tx = _INF
        if dy > 0.0:
            ty = (iy + 1 - py) / dy
        elif dy < 0.0:
            ty = (iy - py) / dy
        else:
            ty = _INF
        # never backwards: after a safe step the cell comes from the rounded position, so a beam
        # running along a grid line (a direction component of ~1e-16) can find the line it is on
        # "behind" it; going back to that parameter would undo the safe step, forever
        if tx < ty:
            t = max(t, tx)
            ix += sx
        else:
            t = max(t, ty)
            iy += sy
        if t > limit:
            return _INF
        if blocked[iy * w + ix]:
            return t


@kernel
def _cast_many(blocked, step, w, h, gx0, gy0, inv_res, ox, oy, ang, limit, out):
    """Static ranges (cells) of beams from world origins ``ox, oy`` along world angles ``ang``."""
    xmax = w - 0.5
    ymax = h - 0.5
    for i in range(ang.size):
        px = min(max(ox[i] * inv_res + gx0, 0.0), xmax)
        py = min(max(oy[i] * inv_res + gy0, 0.0), ymax)
        out[i] = _trace(blocked, step, w, px, py, math.cos(ang[i]), math.sin(ang[i]), limit)


@kernel
def _ray_circle(ox, oy, dx, dy, cx, cy, r):
    px = ox - cx
    py = oy - cy
    b = px * dx + py * dy
    c = px * px + py * py - r * r
    disc = b * b - c
    if disc < 0.0:
        return _INF
    sq = math.sqrt(disc)
    if -b + sq < 0.0:
        return _INF
    if c <= 0.0:
        return 0.0
    return max(-b - sq, 0.0)


@kernel
def _ray_box(ox, oy, dx, dy, cx, cy, hx, hy):
    if dx == 0.0:
        if abs(ox - cx) > hx:
            return _INF
        lo, hi = -_INF, _INF
    else:
        t1 = (cx - hx - ox) / dx
        t2 = (cx + hx - ox) / dx
        lo, hi = min(t1, t2), max(t1, t2)
    if dy == 0.0:
        if abs(oy - cy) > hy:
            return _INF
    else:
        t1 = (cy - hy - oy) / dy
        t2 = (cy + hy - oy) / dy
        lo, hi = max(lo, min(t1, t2)), min(hi, max(t1, t2))
    if lo <= hi and hi >= 0.0:
        return max(lo, 0.0)
    return _INF


@kernel
def _position(k, t, mode, par, first, count, cum, xs, ys):
    """Centre of packed obstacle ``k`` at time ``t`` (as :meth:`Obstacle.positions`)."""
    f0 = first[k]
    n = count[k]
    if n == 1:
        return xs[f0], ys[f0]
    s = par[k, 2] * max(0.0, t - par[k, 3])
    length = cum[f0 + n - 1]
    if length <= 0.0:
        s = 0.0
    elif mode[k] == 0:  # once
        s = min(s, length)
    elif mode[k] == 1:  # loop
        s = np.fmod(s, length)
    else:  # pingpong
        s = length - abs(np.fmod(s, 2.0 * length) - length)
    i = 0
    while i < n - 2 and cum[f0 + i + 1] <= s:
        i += 1
    seg = cum[f0 + i + 1] - cum[f0 + i]
    f = 0.0 if seg <= 0.0 else min(max((s - cum[f0 + i]) / seg, 0.0), 1.0)
    return (xs[f0 + i] + f * (xs[f0 + i + 1] - xs[f0 + i]),
            ys[f0 + i] + f * (ys[f0 + i + 1] - ys[f0 + i]))


@kernel
def scan_kernel(blocked, step, w, h, gx0, gy0, inv_res, res, max_range_m,
                hist, times, angles, mx, my, myaw,
                kind, mode, par, first, count, cum, xs, ys, out):
    """One pass over a scan's beams: pose at each beam's time, static cast, moving shapes.

    ``hist``: pose history rows (t, x, y, yaw, ...; times increasing, yaw unwrapped), interpolated
    linearly and held at the ends (as ``np.interp``). ``times, angles``: each beam's time and
    angle in the laser frame; ``mx, my, myaw``: the laser's mount in base_link. Obstacles packed as by
    :meth:`robotnav.sim.obstacles.ObstacleSet.packed` (``kind`` 0 circle / 1 box; ``par`` rows
    a, b, speed, delay, extent with a = radius or half x, b = half y). Writes ranges (m; inf =
    nothing within ``max_range_m``) to ``out``.
    """
    n = times.size
    m = kind.size
    hn = hist.shape[0]
    limit = max_range_m * inv_res
    xmax = w - 0.5
    ymax = h - 0.5
    # each shape's bounding circle over the scan's time span (centres move at most speed * dt)
    bx = np.empty(m)
    by = np.empty(m)
    br = np.empty(m)
    if n > 0 and m > 0:
        t_lo, t_hi = times.min(), times.max()
        t_mid = 0.5 * (t_lo + t_hi)
        for k in range(m):
            bx[k], by[k] = _position(k, t_mid, mode, par, first, count, cum, xs, ys)
            br[k] = par[k, 4] + par[k, 2] * 0.5 * (t_hi - t_lo) + 1e-6
    for i in range(n):
        t = times[i]
        if t <= hist[0, 0]:
            x, y, yaw = hist[0, 1], hist[0, 2], hist[0, 3]
        elif t >= hist[hn - 1, 0]:
            x, y, yaw = hist[hn - 1, 1], hist[hn - 1, 2], hist[hn - 1, 3]
        else:
            lo, hi = 0, hn - 1  # hist[lo, 0] <= t < hist[hi, 0]
            while hi - lo > 1:
                mid = (lo + hi) >> 1
                if hist[mid, 0] <= t:
                    lo = mid
                else:
                    hi = mid
            f = (t - hist[lo, 0]) / (hist[hi, 0] - hist[lo, 0])
            x = hist[lo, 1] + f * (hist[hi, 1] - hist[lo, 1])
            y = hist[lo, 2] + f * (hist[hi, 2] - hist[lo, 2])
            yaw = hist[lo, 3] + f * (hist[hi, 3] - hist[lo, 3])
        c = math.cos(yaw)
        s = math.sin(yaw)
        ox = x + c * mx - s * my
        oy = y + s * mx + c * my
        a = yaw + myaw + angles[i]
        dx = math.cos(a)
        dy = math.sin(a)
        px = min(max(ox * inv_res + gx0, 0.0), xmax)
        py = min(max(oy * inv_res + gy0, 0.0), ymax)
        r = _trace(blocked, step, w, px, py, dx, dy, limit) * res
        for k in range(m):
            if _ray_circle(ox, oy, dx, dy, bx[k], by[k], br[k]) >= r:
                continue  # the beam misses the shape's sweep, or meets a wall first
            cx, cy = _position(k, t, mode, par, first, count, cum, xs, ys)
            if kind[k] == 0:
                d = _ray_circle(ox, oy, dx, dy, cx, cy, par[k, 0])
            else:
                d = _ray_box(ox, oy, dx, dy, cx, cy, par[k, 0], par[k, 1])
            if d < r:
                r = d
        out[i] = r if r <= max_range_m else _INF


# ------------------------------------------------------------------------------------------------
def _f64(a) -> np.ndarray:
    """A writable, contiguous float64 1-D array (one compiled specialisation for every caller)."""
    a = np.ascontiguousarray(a, dtype=np.float64).ravel()
    return a if a.flags.writeable else a.copy()


def _tables(blocked: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Flat padded blocked cells and safe steps (cells), and the padded height and width."""
    padded = np.pad(blocked, _PAD, mode="constant", constant_values=True)
    if padded.all():
        d = np.zeros(padded.shape)
    else:
        d = ndimage.distance_transform_edt(~padded)  # in cells, between cell centres
    # safe step in cells from anywhere in a cell: D - sqrt(2) (nearest lookup + square cells)
    step = np.ascontiguousarray(np.maximum(d - _SQRT2 * 1.0001, 0.0).ravel())
    h, w = padded.shape
    return np.ascontiguousarray(padded.ravel()), step, int(h), int(w)


class RayCaster:
    """Casts beams against a fixed set of blocked cells (build once per world, cast many times)."""

    def __init__(self, blocked: np.ndarray, resolution: float, origin_xy=(0.0, 0.0)) -> None:
        blocked = np.asarray(blocked, dtype=bool)
        self.resolution = float(resolution)
        self.origin_xy = (float(origin_xy[0]), float(origin_xy[1]))
        self._blocked, self._step, self._h, self._w = _tables(blocked)
        self._inv_res = 1.0 / self.resolution
        # padded-cell coordinate of a world point: p * inv_res + g0
        self._gx0 = _PAD - self.origin_xy[0] * self._inv_res
        self._gy0 = _PAD - self.origin_xy[1] * self._inv_res
        warm_up()

    @classmethod
    def from_grid(cls, grid: OccupancyGrid, **kw) -> RayCaster:
        """A caster for a grid's blocked cells (rotated map origins are not supported)."""
        if grid.origin.yaw != 0.0:
            raise ValueError("ray casting needs a map whose origin yaw is 0")
        return cls(grid.blocked, grid.resolution, (grid.origin.x, grid.origin.y), **kw)

    @classmethod
    def from_field(cls, field: DistanceField, **kw) -> RayCaster:
        """A caster for the blocked cells of a distance field (cells at distance 0)."""
        if field.origin.yaw != 0.0:
            raise ValueError("ray casting needs a map whose origin yaw is 0")
        return cls(field.values <= 0.0, field.resolution, (field.origin.x, field.origin.y), **kw)

    def cast(self, origins_xy, angles, max_range_m: float) -> np.ndarray:
        """Ranges (m) from ``origins_xy`` ((2,) or (N, 2)) along world ``angles`` (N,).

        ``inf`` where nothing solid lies within ``max_range_m``. A beam starting inside a blocked
        cell (or outside the map) has range 0.
        """
        angles = _f64(angles)
        n = angles.size
        org = np.broadcast_to(np.asarray(origins_xy, dtype=float), (n, 2))
        out = np.empty(n)
        _cast_many(self._blocked, self._step, self._w, self._h, self._gx0, self._gy0,
                   self._inv_res, _f64(org[:, 0]), _f64(org[:, 1]), angles,
                   float(max_range_m) * self._inv_res, out)
        out *= self.resolution
        out[out > max_range_m] = np.inf
        return out

    def scan(self, history: np.ndarray, times, angles, mount_xyyaw, max_range_m: float,
             packed_obstacles: PackedShapes) -> np.ndarray:
        """Ranges (m) of a scan whose beams start from a moving laser, each at its own time.

        ``history``: (K, >= 4) rows t, x, y, yaw (unwrapped) of the robot's true pose, times
        increasing; ``times, angles``: per beam (laser frame); ``mount_xyyaw``: the laser in
        base_link; ``packed_obstacles``: moving shapes as packed by ``ObstacleSet.packed()``.
        """
        times = _f64(times)
        out = np.empty(times.size)
        h = np.ascontiguousarray(history, dtype=np.float64)
        if not h.flags.writeable:
            h = h.copy()
        mx, my, myaw = mount_xyyaw
        scan_kernel(self._blocked, self._step, self._w, self._h, self._gx0, self._gy0,
                    self._inv_res, self.resolution, float(max_range_m), h, times, _f64(angles),
                    float(mx), float(my), float(myaw), *packed_obstacles, out)
        return out


def warm_up() -> None:
    """Load (or, once per machine, compile) the casting loops now rather than in the first scan."""
    if getattr(_cast_many, "signatures", None) and getattr(scan_kernel, "signatures", None):
        return  # already loaded in this process
    blocked, step, h, w = _tables(np.zeros((3, 3), dtype=bool))
    one = np.ones(1)
    _cast_many(blocked, step, w, h, 2.0, 2.0, 1.0, one, one, one, 4.0, np.empty(1))
    hist = np.zeros((2, 4))
    hist[1, 0] = 1.0
    kind = np.array([0, 1], dtype=np.int64)
    mode = np.array([0, 2], dtype=np.int64)
    par = np.array([[0.1, 0.0, 0.5, 0.0, 0.1], [0.1, 0.1, 0.5, 0.0, 0.15]])
    first, count = np.array([0, 1], dtype=np.int64), np.array([1, 2], dtype=np.int64)
    pts = np.array([0.5, 0.5, 1.5])
    scan_kernel(blocked, step, w, h, 2.0, 2.0, 1.0, 1.0, 4.0, hist, one * 0.5, one, 0.0, 0.0, 0.0,
                kind, mode, par, first, count, pts, pts, pts, np.empty(1))


def raycast(field: DistanceField, origin_xy, angles: np.ndarray, max_range_m: float) -> np.ndarray:
    """One-off cast against a distance field's blocked cells (build a RayCaster to cast often)."""
    return RayCaster.from_field(field).cast(origin_xy, angles, max_range_m)


# ------------------------------------------------------------------------------------------------
# moving shapes: exact intersections, beams x shapes
def ray_circles(ox, oy, dx, dy, cx, cy, radius) -> np.ndarray:
    """Distance along unit rays to circles: rays (N,) x circles broadcast to (N, M); inf = miss.

    ``ox, oy, dx, dy`` have shape (N, 1) (or broadcast to it); ``cx, cy`` (N, M) or (M,);
    ``radius`` (M,). A ray starting inside a circle has distance 0.
    """
    px = ox - cx
    py = oy - cy
    b = px * dx + py * dy
    c = px * px + py * py - radius * radius
    disc = b * b - c
    with np.errstate(invalid="ignore"):
        sq = np.sqrt(disc)
    t_near = -b - sq
    t_far = -b + sq
    t = np.where(c <= 0.0, 0.0, t_near)
    ok = (disc >= 0.0) & (t_far >= 0.0)
    return np.where(ok, np.maximum(t, 0.0), np.inf)


def ray_boxes(ox, oy, dx, dy, cx, cy, half_x, half_y) -> np.ndarray:
    """Distance along unit rays to axis-aligned boxes (slab method), shapes as in ray_circles."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_x = 1.0 / dx
        inv_y = 1.0 / dy
        tx1 = (cx - half_x - ox) * inv_x
        tx2 = (cx + half_x - ox) * inv_x
        ty1 = (cy - half_y - oy) * inv_y
        ty2 = (cy + half_y - oy) * inv_y
        # a ray parallel to a slab: inside the slab spans all t, outside none
        in_x = np.abs(ox - cx) <= half_x
        in_y = np.abs(oy - cy) <= half_y
        tx_lo = np.where(dx == 0.0, np.where(in_x, -np.inf, np.inf), np.minimum(tx1, tx2))
        tx_hi = np.where(dx == 0.0, np.where(in_x, np.inf, -np.inf), np.maximum(tx1, tx2))
        ty_lo = np.where(dy == 0.0, np.where(in_y, -np.inf, np.inf), np.minimum(ty1, ty2))
        ty_hi = np.where(dy == 0.0, np.where(in_y, np.inf, -np.inf), np.maximum(ty1, ty2))
    t_enter = np.maximum(tx_lo, ty_lo)
    t_exit = np.minimum(tx_hi, ty_hi)
    ok = (t_enter <= t_exit) & (t_exit >= 0.0)
    return np.where(ok, np.maximum(t_enter, 0.0), np.inf)


# ------------------------------------------------------------------------------------------------
def reference_ranges(blocked: np.ndarray, resolution: float, origin_xy, origins_xy, angles,
                     max_range_m: float) -> np.ndarray:
    """Reference: walk every beam through the grid one cell at a time (Amanatides-Woo), in Python.

    Slow and obvious, exact: the distance at which each beam enters its first blocked cell, with
    outside the map solid; 0 for a beam starting in a blocked cell; inf beyond ``max_range_m``.
    """
    blocked = np.asarray(blocked, dtype=bool)
    rows, cols = blocked.shape
    angles = np.asarray(angles, dtype=float).ravel()
    org = np.broadcast_to(np.asarray(origins_xy, dtype=float), (angles.size, 2))
    limit = max_range_m / resolution
    out = np.full(angles.size, np.inf)

    def solid(ix, iy):
        return ix < 0 or iy < 0 or ix >= cols or iy >= rows or bool(blocked[iy, ix])

    for i in range(angles.size):  # deliberately per beam and per cell: the reference
        x = (org[i, 0] - origin_xy[0]) / resolution
        y = (org[i, 1] - origin_xy[1]) / resolution
        ix, iy = math.floor(x), math.floor(y)
        if solid(ix, iy):
            out[i] = 0.0
            continue
        dx, dy = math.cos(angles[i]), math.sin(angles[i])
        sx, sy = (1 if dx > 0 else -1), (1 if dy > 0 else -1)
        tx = ((ix + (dx > 0)) - x) / dx if dx != 0 else math.inf
        ty = ((iy + (dy > 0)) - y) / dy if dy != 0 else math.inf
        ddx = abs(1.0 / dx) if dx != 0 else math.inf
        ddy = abs(1.0 / dy) if dy != 0 else math.inf
        while True:
            if tx < ty:
                t, ix, tx = tx, ix + sx, tx + ddx
            else:
                t, iy, ty = ty, iy + sy, ty + ddy
            if t > limit:
                break
            if solid(ix, iy):
                out[i] = t * resolution
                break
    return out
