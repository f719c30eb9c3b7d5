"""How well a built map agrees with a true one (the simulator's world), both in one frame."""

from __future__ import annotations

import numpy as np

from robotnav.maps.grid import OccupancyGrid


def compare_maps(built: OccupancyGrid, truth: OccupancyGrid) -> dict:
    """Figures over the built map's known cells (occupied or free), looked up in ``truth`` at each
    cell's centre: ``agreement`` (fraction whose occupied/free matches), ``walls_within_one_cell``
    (fraction of built occupied cells within one cell, diagonal included, of a true occupied cell)
    and ``wall_offset_cells_p50`` / ``_p95``. Cells outside the true map count as occupied there."""
    unknown = built.unknown if built.unknown is not None else np.zeros(built.shape, dtype=bool)
    iy, ix = np.nonzero(~unknown)
    xy = built.cell_to_world(ix, iy)
    tx, ty = truth.world_to_cell(xy)
    inside = truth.in_bounds(tx, ty)
    txc = np.clip(tx, 0, truth.shape[1] - 1)
    tyc = np.clip(ty, 0, truth.shape[0] - 1)
    t_occ = np.where(inside, truth.occupied[tyc, txc], True)
    b_occ = built.occupied[iy, ix]
    n = int(b_occ.size)
    agree = float(np.mean(t_occ == b_occ)) if n else 0.0
    # distance from each built wall cell's centre to the nearest true occupied cell's centre
    occ_truth = truth.with_occupied(truth.occupied)
    field = occ_truth.distance
    w = xy[b_occ]
    d_cells = field.distance_at(w) / truth.resolution if len(w) else np.zeros(0)
    d_cells = np.where(truth.contains(w), d_cells, 0.0) if len(w) else d_cells
    within = float(np.mean(d_cells <= np.sqrt(2.0) + 1e-6)) if len(w) else 0.0
    t_free = ~t_occ
    return {
        "known_cells": n,
        "agreement": round(agree, 4),
        "occupied_agreement": round(float(np.mean(t_occ[b_occ])) if b_occ.any() else 0.0, 4),
        "free_agreement": round(float(np.mean(t_free[~b_occ])) if (~b_occ).any() else 0.0, 4),
        "walls_within_one_cell": round(within, 4),
        "wall_offset_cells_p50": round(float(np.median(d_cells)), 3) if len(w) else None,
        "wall_offset_cells_p95": round(float(np.percentile(d_cells, 95)), 3) if len(w) else None,
    }
