"""Vectorised ray casting: the static world by sphere tracing, moving shapes analytically.

Static world (:class:`RayCaster`). The solid is the union of the grid's blocked cells (squares),
and everything outside the map. Every beam is advanced at once by a *safe step* read from a
nearest-cell lookup: for a point anywhere in cell ``c`` the distance to the nearest blocked square
is at least ``D(c) - sqrt(2) * res``, where ``D`` is the Euclidean distance transform between cell
centres. After a fixed number of such iterations (most beams are then within a cell and a half of
a wall, where the safe step is zero), every beam walks the next cells along it *exactly*: the
crossings of the next ``k`` vertical and ``k`` horizontal grid lines are merged (one sort per
beam, all beams at once) and the cells between them looked up, so a range is where the beam
enters its first blocked cell, as an exact grid traversal would find it. Beams that meet nothing
in their walk (grazing a wall, or still far from one) take one more sphere step and walk again;
the fewer they are, the longer their walk, so the tail costs a few iterations. The only Python
loops are over iterations, never over beams or cells.

Moving shapes (:func:`ray_circles`, :func:`ray_boxes`): exact ray-circle and ray-box (slab)
intersections, vectorised over beams x shapes.

:func:`reference_ranges` is the slow, obvious reference that the tests and ``robotnav bench
raycast`` compare against: a per-beam, per-cell grid traversal in pure Python.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from robotnav.maps.grid import DistanceField, OccupancyGrid

_SQRT2 = math.sqrt(2.0)


class RayCaster:
    """Casts beams against a fixed set of blocked cells (build once per world, cast many times)."""

    def __init__(self, blocked: np.ndarray, resolution: float, origin_xy=(0.0, 0.0),
                 bulk_iter: int = 10, refine_steps: int = 8, march_budget: int = 8192,
                 max_march: int = 64, max_iter: int = 400) -> None:
        blocked = np.asarray(blocked, dtype=bool)
        self.resolution = float(resolution)
        self.origin_xy = (float(origin_xy[0]), float(origin_xy[1]))
        self.bulk_iter = int(bulk_iter)
        self.refine_steps = int(refine_steps)
        self.march_budget = int(march_budget)
        self.max_march = max(int(max_march), self.refine_steps)
        self.max_iter = int(max_iter)
        # a blocked border: outside the map is solid, and sphere steps never leave the array
        self._pad = pad = 2
        padded = np.pad(blocked, pad, mode="constant", constant_values=True)
        self._h, self._w = padded.shape
        if padded.all():
            d = np.zeros(padded.shape)
        else:
            d = ndimage.distance_transform_edt(~padded)  # in cells, between cell centres
        # safe step in cells from anywhere in a cell: D - sqrt(2) (nearest lookup + square cells)
        self._step = np.maximum(d - _SQRT2 * 1.0001, 0.0).ravel()
        self._blocked = padded.ravel()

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

    # ----------------------------------------------------------------------------------------
    def _walk(self, o: np.ndarray, d: np.ndarray, t: np.ndarray, k: int):
        """Exact traversal of the cells a beam crosses next: (hit, range, t after the walk).

        Positions ``o + d t`` are in padded-cell units. Every cell along a beam is entered across
        a vertical or a horizontal grid line, so the cells entered at the next ``k`` crossings of
        each kind are all the cells up to ``bound`` (the nearer of the two k-th crossings); the
        range is the earliest crossing into a blocked cell. No sorting, no per-beam loop.
        """
        j = np.arange(k, dtype=float)[None, :]
        w, h = self._w, self._h
        ends, per_axis = [], []
        for axis in (0, 1):
            other = 1 - axis
            da = d[axis][:, None]
            fl = np.floor(o[axis] + d[axis] * t)[:, None]
            pos = da > 0
            lines = np.where(pos, fl + 1.0 + j, fl - j)
            tc = (lines - o[axis][:, None]) / da
            ends.append(tc[:, -1])
            entered = np.where(pos, lines, lines - 1.0).astype(np.intp)  # the cell past the line
            across = (o[other][:, None] + d[other][:, None] * tc).astype(np.intp)
            np.clip(entered, 0, (w if axis == 0 else h) - 1, out=entered)
            np.clip(across, 0, (h if axis == 0 else w) - 1, out=across)
            flat = across * w + entered if axis == 0 else entered * w + across
            per_axis.append((tc, flat))
        bound = np.minimum(ends[0], ends[1])  # every cell up to here has been looked at
        rng = np.full(t.shape, np.inf)
        for tc, flat in per_axis:
            solid = self._blocked[flat] & (tc <= bound[:, None])
            rng = np.minimum(rng, np.where(solid, tc, np.inf).min(axis=1))
        hit = np.isfinite(rng)
        return hit, rng, bound

    def cast(self, origins_xy, angles, max_range_m: float) -> np.ndarray:
        """Ranges (m) from ``origins_xy`` ((2,) or (N, 2)) along world ``angles`` (N,).

        ``inf`` where nothing solid lies within ``max_range_m``. A beam starting inside a blocked
        cell (or outside the map) has range 0.
        """
        angles = np.asarray(angles, dtype=float).ravel()
        n = angles.size
        res = self.resolution
        org = np.broadcast_to(np.asarray(origins_xy, dtype=float), (n, 2))
        # positions in padded-cell units: row 0 = x, row 1 = y
        o = np.empty((2, n))
        o[0] = (org[:, 0] - self.origin_xy[0]) / res + self._pad
        o[1] = (org[:, 1] - self.origin_xy[1]) / res + self._pad
        np.clip(o[0], 0.0, self._w - 0.5, out=o[0])
        np.clip(o[1], 0.0, self._h - 0.5, out=o[1])
        d = np.stack([np.cos(angles), np.sin(angles)])
        d[np.abs(d) < 1e-12] = 1e-12  # no exact zeros: a parallel grid line is crossed "never"
        w = self._w
        step_tab, blocked_tab = self._step, self._blocked
        out = np.full(n, np.inf)
        limit = float(max_range_m) / res

        def cell(p):  # flat cell index of positions p (2, ...)
            ip = p.astype(np.intp)
            return ip[1] * w + ip[0]

        inside = blocked_tab[cell(o)]
        out[inside] = 0.0
        ids = np.flatnonzero(~inside)
        o, d = o[:, ids], d[:, ids]
        t = np.zeros(ids.size)
        # phase 1: sphere tracing of all beams at once, with no bookkeeping per iteration
        for _ in range(self.bulk_iter):
            step = step_tab[cell(o + d * t)]
            t += step
            if not step.any():
                break
        # phase 2: walk the grid cells ahead of each beam exactly (the crossings of the next k
        # vertical and k horizontal grid lines, merged); the first blocked cell gives the range.
        # Beams that meet nothing (grazing, or still far from a wall) take a sphere step and go
        # on; the fewer they are, the more cells each walks per iteration.
        for _ in range(self.max_iter):
            keep = t <= limit
            if not keep.all():
                ids, o, d, t = ids[keep], o[:, keep], d[:, keep], t[keep]
            if ids.size == 0:
                break
            k = min(self.max_march, max(self.refine_steps, self.march_budget // ids.size))
            hit, rng, t = self._walk(o, d, t, k)
            if hit.any():
                out[ids[hit]] = rng[hit] * res
                miss = ~hit
                ids, o, d, t = ids[miss], o[:, miss], d[:, miss], t[miss]
            if ids.size:
                t += step_tab[cell(o + d * t)]
        out[out > max_range_m] = np.inf
        return out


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
