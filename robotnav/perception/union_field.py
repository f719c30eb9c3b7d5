"""The clearance field of a costmap (static map + a few more blocked cells), without a whole-map EDT.

The distance from a cell centre to the nearest blocked cell of the union is the smaller of its
distance to the static map's blocked cells (the static field, computed once) and its distance to
the extra cells. The extra cells (the local obstacle layer) lie in a small bounding box ``B``, and
a cell's distance to any of them is at least its distance to ``B``; so only cells nearer to ``B``
than to the static obstacles can change. One Euclidean distance transform of the extra cells over
the bounding box of those cells (which contains ``B``) and an elementwise minimum give the same
array as the EDT of the whole union, bit for bit: both are ``resolution * sqrt(integer squared
distance)`` of the nearest blocked centre, and the minimum commutes with that monotone map.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from robotnav.maps.grid import DistanceField, OccupancyGrid


def union_distance(base: OccupancyGrid, grid: OccupancyGrid) -> DistanceField:
    """``grid.distance`` for a ``grid`` of ``base``'s geometry whose blocked cells include all of
    ``base``'s, computed from ``base.distance`` (falls back to the full EDT otherwise)."""
    blocked, base_blocked = grid.blocked, base.blocked
    if (grid.shape != base.shape or grid.resolution != base.resolution or grid.origin != base.origin
            or not base_blocked.any() or (base_blocked & ~blocked).any()):
        return grid.distance
    extra = blocked & ~base_blocked
    if not extra.any():
        return base.distance
    res = base.resolution
    d0 = base.distance.values
    rows, cols = np.flatnonzero(extra.any(axis=1)), np.flatnonzero(extra.any(axis=0))
    y0, y1, x0, x1 = int(rows[0]), int(rows[-1]), int(cols[0]), int(cols[-1])
    # only cells nearer to the box than to a static obstacle may change: first the band of the
    # largest static clearance around the box, then within it the squared distance (cells, exact
    # integers) to the box against the squared clearance (+ 0.5: conservative against rounding)
    ny, nx = d0.shape
    reach = int(np.ceil(float(d0.max()) / res)) + 1
    r0, r1 = max(y0 - reach, 0), min(y1 + reach, ny - 1)
    c0, c1 = max(x0 - reach, 0), min(x1 + reach, nx - 1)
    ix, iy = np.arange(c0, c1 + 1), np.arange(r0, r1 + 1)
    dx = np.maximum(np.maximum(x0 - ix, ix - x1), 0).astype(float)
    dy = np.maximum(np.maximum(y0 - iy, iy - y1), 0).astype(float)
    dc = d0[r0:r1 + 1, c0:c1 + 1] * (1.0 / res)
    dc *= dc
    dc += 0.5
    near = (dx * dx)[None, :] + (dy * dy)[:, None] < dc
    rows, cols = np.flatnonzero(near.any(axis=1)), np.flatnonzero(near.any(axis=0))
    win = np.s_[r0 + int(rows[0]):r0 + int(rows[-1]) + 1, c0 + int(cols[0]):c0 + int(cols[-1]) + 1]
    values = d0.copy()
    local = ndimage.distance_transform_edt(~extra[win]) * res
    np.minimum(values[win], local, out=values[win])
    values.setflags(write=False)
    return DistanceField(values, res, base.origin)


def with_union_distance(base: OccupancyGrid, occupied: np.ndarray) -> OccupancyGrid:
    """``base.with_occupied(occupied)`` whose ``distance`` is already filled in by
    :func:`union_distance` (``occupied`` must include ``base.occupied``)."""
    grid = base.with_occupied(occupied)
    # OccupancyGrid.distance is a functools.cached_property: its value lives in the instance dict
    grid.__dict__["distance"] = union_distance(base, grid)
    return grid
