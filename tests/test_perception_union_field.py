"""The costmap's clearance field from the static field plus a windowed EDT equals the whole-map EDT."""

import numpy as np
import pytest

from robotnav.core.types import Pose2D
from robotnav.maps.grid import OccupancyGrid
from robotnav.perception.union_field import union_distance, with_union_distance


def _room(seed=0, unknown=False):
    rng = np.random.default_rng(seed)
    occ = np.zeros((90, 70), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[40, 10:50] = True
    occ |= rng.random(occ.shape) < 0.002
    unk = np.zeros_like(occ)
    if unknown:
        unk[60:70, 50:65] = True
    return OccupancyGrid(occ, 0.05, Pose2D(-1.0, 2.0, 0.0), unknown=unk)


@pytest.mark.parametrize("seed", range(40))
def test_union_field_is_bitwise_the_whole_map_edt(seed):
    base = _room(seed % 4, unknown=seed % 2 == 1)
    rng = np.random.default_rng(100 + seed)
    occ = base.occupied.copy()
    cy, cx, w = rng.integers(0, 90), rng.integers(0, 70), rng.integers(1, 40)
    blob = rng.random(occ.shape) < rng.choice([0.002, 0.02, 0.3])
    box = np.zeros_like(occ)
    box[max(cy - w, 0):cy + w, max(cx - w, 0):cx + w] = True
    occ |= blob & box
    occ[cy, cx] = True  # at least one extra cell, possibly on the border
    fast = with_union_distance(base, occ).distance.values
    full = base.with_occupied(occ).distance.values
    assert np.array_equal(fast, full)
    assert not fast.flags.writeable


def test_union_field_falls_back_or_reuses_when_it_cannot_help():
    base = _room()
    assert union_distance(base, base.with_occupied(base.occupied.copy())) is base.distance
    fewer = base.occupied.copy()
    fewer[40, 10:50] = False  # a wall removed: not a superset, so the whole EDT is taken
    g = base.with_occupied(fewer)
    assert np.array_equal(union_distance(base, g).values, g.distance.values)
    empty = OccupancyGrid(np.zeros((20, 20), bool), 0.1)
    occ = np.zeros((20, 20), bool)
    occ[5, 5] = True
    assert np.array_equal(with_union_distance(empty, occ).distance.values,
                          empty.with_occupied(occ).distance.values)
