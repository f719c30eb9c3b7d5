"""The passing policy's room probe as one compiled loop (numba, ``cache=True``).

:meth:`robotnav.navigation.passing.PassingPolicy._room` asks, for each of S stations along the
path, how far out to one side the footprint keeps its clearance from the static map: the first
lateral offset (of L, ``probe_step_m`` apart) where the clearance field drops below the
threshold. In numpy that is an (S, L, 2) array of points, a bilinear lookup of every one of them
and an argmax: ~1000 points per side, twice a cycle, all of them read although only the ones up
to the first blocked offset matter. :func:`first_blocked` walks each station outwards and stops at
its first blocked offset (or at the smallest one found so far: only the minimum is wanted), with
the same arithmetic as :meth:`robotnav.maps.grid.DistanceField.distance_at`, point by point, so
its answer is the numpy one's exactly.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.compiled import kernel


@kernel
def _distance_at(px, py, padded, ox, oy, c, s, rotated, res, w, h):
    """``DistanceField.distance_at`` of one point (the same operations in the same order)."""
    dx = px - ox
    dy = py - oy
    if rotated:
        dx, dy = c * dx + s * dy, -s * dx + c * dy
    fx = dx / res
    fy = dy / res
    if fx < 0 or fy < 0 or fx >= w or fy >= h:
        return 0.0
    gx = min(max(fx - 0.5 + 1.0, 0.0), padded.shape[1] - 1.000001)
    gy = min(max(fy - 0.5 + 1.0, 0.0), padded.shape[0] - 1.000001)
    x0 = int(gx)
    y0 = int(gy)
    tx = gx - x0
    ty = gy - y0
    return (padded[y0, x0] * (1 - tx) * (1 - ty) + padded[y0, x0 + 1] * tx * (1 - ty)
            + padded[y0 + 1, x0] * (1 - tx) * ty + padded[y0 + 1, x0 + 1] * tx * ty)


@kernel
def first_blocked(base, nx, ny, side, offs, padded, ox, oy, oyaw, res, w, h, threshold):
    """The smallest, over the stations ``base`` (S, 2), of the index of the first offset in
    ``offs`` at which the point ``base + side * off * n`` reads less than ``threshold`` (``len(offs)``
    where none does)."""
    c = math.cos(oyaw)
    s = math.sin(oyaw)
    rotated = oyaw != 0.0
    best = offs.shape[0]
    for i in range(base.shape[0]):
        bx = base[i, 0]
        by = base[i, 1]
        for j in range(best):
            k = side * offs[j]
            d = _distance_at(bx + k * nx, by + k * ny, padded, ox, oy, c, s, rotated, res, w, h)
            if not d >= threshold:
                best = j
                break
        if best == 0:
            break
    return best


@kernel
def room_both_sides(stations, nx, ny, offs, padded, ox, oy, oyaw, res, w, h, threshold):
    """(right, left): the room (m) to each side of the path, as ``PassingPolicy._room`` gives it
    for ``side`` -1 and +1 over the same ``stations`` (one call instead of two)."""
    right = first_blocked(stations, nx, ny, -1.0, offs, padded, ox, oy, oyaw, res, w, h, threshold)
    left = first_blocked(stations, nx, ny, 1.0, offs, padded, ox, oy, oyaw, res, w, h, threshold)
    return (0.0 if right == 0 else offs[right - 1]), (0.0 if left == 0 else offs[left - 1])


def warm_up() -> None:
    """Compile (or load from the cache) before the first control cycle needs it."""
    padded = np.zeros((4, 4))
    first_blocked(np.zeros((1, 2)), 0.0, 1.0, -1.0, np.zeros(2), padded, 0.0, 0.0, 0.0, 0.05, 2, 2, 0.1)
    for writable in (False, True):  # a map's field is read-only
        padded.setflags(write=writable)
        room_both_sides(np.zeros((1, 2)), 0.0, 1.0, np.zeros(2), padded, 0.0, 0.0, 0.0, 0.05, 2, 2, 0.1)
