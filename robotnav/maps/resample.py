"""Resampling a grid to another resolution (benchmarks at finer grids; coarse costmaps)."""

from __future__ import annotations

import dataclasses

import numpy as np

from robotnav.maps.grid import OccupancyGrid


def resampled(grid: OccupancyGrid, resolution: float) -> OccupancyGrid:
    """The same area at ``resolution`` m/cell; each new cell takes the value under its centre.

    Refining by an integer factor (0.05 -> 0.025) repeats every cell exactly, so obstacles keep
    their size and place. The origin is kept; the extent is rounded to whole new cells.
    """
    if not resolution > 0:
        raise ValueError(f"resolution must be > 0, got {resolution}")
    ny, nx = grid.shape
    nx2 = max(1, int(round(nx * grid.resolution / resolution)))
    ny2 = max(1, int(round(ny * grid.resolution / resolution)))
    # source cell under each new cell centre (in grid-local coordinates, origin yaw preserved)
    ix = np.minimum(((np.arange(nx2) + 0.5) * resolution / grid.resolution).astype(np.intp), nx - 1)
    iy = np.minimum(((np.arange(ny2) + 0.5) * resolution / grid.resolution).astype(np.intp), ny - 1)
    occ = grid.occupied[np.ix_(iy, ix)]
    assert grid.unknown is not None  # OccupancyGrid.__post_init__ fills it
    unk = grid.unknown[np.ix_(iy, ix)]
    return dataclasses.replace(grid, occupied=occ, unknown=unk, resolution=float(resolution),
                               name=f"{grid.name}@{resolution:g}")
