"""The costmap's compiled kernels give the numpy formulations' results bit for bit (the union field
as a whole is checked against the whole-map EDT in test_perception_union_field.py)."""

import numpy as np
import pytest
from scipy import ndimage

from robotnav.core.types import Pose2D
from robotnav.maps.grid import OccupancyGrid
from robotnav.perception import _costmap_kernels as k
from robotnav.perception.local_layer import LocalLayer
from robotnav.perception.params import PerceptionParams
from tests import perception_reference as ref


@pytest.mark.parametrize("seed", range(12))
def test_squared_edt_is_scipys_exact_edt(seed):
    rng = np.random.default_rng(seed)
    zero = rng.random(tuple(rng.integers(1, 70, size=2))) < rng.choice([0.001, 0.01, 0.1, 0.5])
    zero.flat[rng.integers(zero.size)] = True
    assert np.array_equal(np.sqrt(k.squared_edt(zero)), ndimage.distance_transform_edt(~zero))


def test_squared_edt_without_any_zero_cell_is_infinite():
    assert np.isinf(k.squared_edt(np.zeros((3, 4), bool))).all()


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("layer_res", [0.05, 0.02, 0.03])
def test_overlay_is_the_numpy_formulation(seed, layer_res):
    rng = np.random.default_rng(seed)
    grid = OccupancyGrid(np.zeros((rng.integers(30, 90), rng.integers(30, 90)), bool), 0.05, Pose2D())
    layer = LocalLayer(PerceptionParams(local_size_m=1.5, local_resolution_m=layer_res))
    layer.recenter(rng.uniform(-0.5, 5.0, 2))  # partly or wholly off the map too
    layer._occ = rng.random((layer.n, layer.n)) < rng.choice([0.01, 0.2])
    assert np.array_equal(layer.overlay(grid), ref.overlay(layer, grid))


@pytest.mark.parametrize("seed", range(8))
def test_costmap_is_the_static_map_and_the_layer_with_a_whole_map_edt(seed):
    from robotnav.perception.perception import Perception

    rng = np.random.default_rng(seed)
    occ = np.zeros((80, 70), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ |= rng.random(occ.shape) < 0.003
    unk = np.zeros_like(occ)
    unk[30:40, 20:35] = seed % 2 == 1  # the layer may cover unknown cells, which are blocked already
    static = OccupancyGrid(occ, 0.05, Pose2D(), unknown=unk)
    perc = Perception(PerceptionParams(local_size_m=2.0), static, 0.2)
    for _ in range(3):
        perc.layer.recenter(rng.uniform(0.5, 3.0, 2))
        perc.layer._occ = rng.random((perc.layer.n, perc.layer.n)) < rng.choice([0.0, 0.01, 0.1])
        perc.layer.version += 1
        want = static.occupied | ref.overlay(perc.layer, static)
        cm = perc.costmap()
        assert np.array_equal(cm.occupied, want)
        assert np.array_equal(cm.distance.values, static.with_occupied(want).distance.values)
        assert (cm is static) == np.array_equal(want, static.occupied)


def test_union_cells_outside_the_box_it_is_given_copies_the_map():
    """Outside the rows and columns it is told to look at, the union is the map's cells and
    nothing there counts as a change or an addition (the caller's window of the layer and of the
    previous costmap); inside, it is the whole-map union."""
    rng = np.random.default_rng(2)
    occupied = rng.random((40, 50)) < 0.05
    covered = np.zeros_like(occupied)
    covered[10:20, 5:25] = rng.random((10, 20)) < 0.3
    previous = occupied.copy()
    previous[12:18, 8:12] = True
    whole = k.union_cells(occupied, covered, occupied, previous, 0, 40, 0, 50)
    boxed = k.union_cells(occupied, covered, occupied, previous, 10, 20, 5, 25)
    assert np.array_equal(whole[0], occupied | covered) and np.array_equal(boxed[0], whole[0])
    assert boxed[1:3] == whole[1:3] and np.array_equal(boxed[3], whole[3]) and boxed[4:] == whole[4:]
    outside = k.union_cells(occupied, covered, occupied, previous, 30, 40, 30, 50)
    assert np.array_equal(outside[0], occupied) and outside[1:3] == (False, False) and not outside[3].any()


@pytest.mark.parametrize("seed", range(8))
def test_clearance_at_points_is_the_costmap_fields_lookup_without_building_the_field(seed):
    """The costmap's clearance at points (the blocked-path check's question) is its field's
    bilinear lookup bit for bit, whether the field was built or not, and asking it does not
    build the field: on points over the layer, on cell centres and edges, near the map's border
    and off the map."""
    from robotnav.perception.perception import Perception

    rng = np.random.default_rng(100 + seed)
    occ = np.zeros((80, 70), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ |= rng.random(occ.shape) < 0.003
    static = OccupancyGrid(occ, 0.05, Pose2D(), unknown=np.zeros_like(occ))
    perc = Perception(PerceptionParams(local_size_m=2.0), static, 0.2)
    lazy = 0
    for _ in range(4):
        perc.layer.recenter(rng.uniform(0.5, 3.0, 2))
        perc.layer._occ = rng.random((perc.layer.n, perc.layer.n)) < rng.choice([0.0, 0.01, 0.1])
        perc.layer.version += 1
        xy = np.vstack([rng.uniform(-0.2, 3.7, (300, 2)),                       # on and off the map
                        (rng.integers(0, 70, (40, 2)) + rng.choice([0.0, 0.5], (40, 2))) * 0.05])
        got = perc.clearance_at(xy)
        built = "distance" in perc._costmap.__dict__
        lazy += not built
        want = static.with_occupied(perc.costmap().occupied).distance.distance_at(xy)
        assert np.array_equal(got, want)
        assert np.array_equal(perc.clearance_at(xy), want)  # and once the field is built
    assert lazy > 0  # some answers came without the field
