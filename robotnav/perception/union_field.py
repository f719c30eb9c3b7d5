"""The clearance field of a costmap (static map + a few more blocked cells), without a whole-map EDT.

The distance from a cell centre to the nearest blocked cell of the union is the smaller of its
distance to the static map's blocked cells (the static field, computed once) and its distance to
the extra cells. The extra cells (the local obstacle layer) lie in a small bounding box ``B``, and
a cell's distance to any of them is at least its distance to ``B``; so only cells nearer to ``B``
than to the static obstacles can change. One Euclidean distance transform of the extra cells over
the bounding box of those cells (which contains ``B``) and an elementwise minimum give the same
array as the EDT of the whole union, bit for bit: both are ``resolution * sqrt(integer squared
distance)`` of the nearest blocked centre, and the minimum commutes with that monotone map. The
window, the transform and the minimum are one compiled kernel
(:func:`robotnav.perception._costmap_kernels.union_values`).
"""

from __future__ import annotations

import numpy as np

from robotnav.maps.grid import DistanceField, OccupancyGrid
from robotnav.perception import _costmap_kernels


def union_distance(base: OccupancyGrid, grid: OccupancyGrid, base_max: float | None = None) -> DistanceField:
    """``grid.distance`` for a ``grid`` of ``base``'s geometry whose blocked cells include all of
    ``base``'s, computed from ``base.distance`` (falls back to the full EDT otherwise);
    ``base_max``: the largest value of ``base.distance`` if known."""
    blocked, base_blocked = grid.blocked, base.blocked
    if (grid.shape != base.shape or grid.resolution != base.resolution or grid.origin != base.origin
            or not base_blocked.any() or (base_blocked & ~blocked).any()):
        return grid.distance
    extra = blocked & ~base_blocked
    if not extra.any():
        return base.distance
    rows = np.flatnonzero(extra.any(axis=1))
    y0, y1 = int(rows[0]), int(rows[-1])
    cols = np.flatnonzero(extra[y0:y1 + 1].any(axis=0))
    return union_field_values(base, extra, (y0, y1, int(cols[0]), int(cols[-1])), base_max)


def union_field_values(base: OccupancyGrid, extra: np.ndarray, box: tuple[int, int, int, int],
                       base_max: float | None) -> DistanceField:
    """``base.distance`` with the ``extra`` cells (at least one, within ``box`` = rows ``y0..y1``,
    columns ``x0..x1``) blocked too; ``base`` has blocked cells."""
    d0 = base.distance.values
    values = _costmap_kernels.union_values(d0, float(d0.max()) if base_max is None else base_max, extra,
                                           *box, base.resolution)
    values.setflags(write=False)
    return DistanceField(values, base.resolution, base.origin)


def with_extra_cells(base: OccupancyGrid, occupied: np.ndarray, extra: np.ndarray,
                     box: tuple[int, int, int, int], base_max: float | None = None) -> OccupancyGrid:
    """``base.with_occupied(occupied)`` for an ``occupied`` that includes ``base.occupied`` and
    blocks exactly the ``extra`` cells (bounding box ``box``, ``(y0, y1, x0, x1)``, empty when
    ``y1 < y0``) more than ``base`` does, its ``distance`` filled in as :func:`union_distance`
    would (what :func:`robotnav.perception._costmap_kernels.union_cells` finds)."""
    grid = base.with_occupied(occupied)
    if box[1] < box[0]:
        field = base.distance
    elif not base.blocked.any():
        field = grid.distance
    else:
        field = union_field_values(base, extra, box, base_max)
    # OccupancyGrid.distance is a functools.cached_property: its value lives in the instance dict
    grid.__dict__["distance"] = field
    return grid


def with_union_distance(base: OccupancyGrid, occupied: np.ndarray, base_max: float | None = None
                        ) -> OccupancyGrid:
    """``base.with_occupied(occupied)`` whose ``distance`` is already filled in by
    :func:`union_distance` (``occupied`` must include ``base.occupied``; ``base_max`` as there)."""
    grid = base.with_occupied(occupied)
    # OccupancyGrid.distance is a functools.cached_property: its value lives in the instance dict
    grid.__dict__["distance"] = union_distance(base, grid, base_max)
    return grid
