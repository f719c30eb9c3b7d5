import math

import numpy as np
import pytest

from robotnav.core.errors import MapError
from robotnav.core.types import Pose2D
from robotnav.maps.grid import OccupancyGrid
from robotnav.maps.io import load_map, save_map


def box_grid():
    occ = np.zeros((40, 60), dtype=bool)  # 3 m x 2 m at 0.05
    occ[10:20, 30:32] = True
    return OccupancyGrid(occ, 0.05, Pose2D(-1.0, -0.5, 0.0))


def test_world_cell_roundtrip_origin_lower_left():
    g = box_grid()
    ix, iy = g.world_to_cell(np.array([[-1.0 + 0.025, -0.5 + 0.025]]))
    assert (ix[0], iy[0]) == (0, 0)
    c = g.cell_to_world(59, 39)
    assert c == pytest.approx([-1.0 + 2.975, -0.5 + 1.975])
    assert not g.contains([[-1.01, 0.0]])[0]


def test_distance_field_matches_brute_force():
    g = box_grid()
    pts = np.array([[0.6, 0.3], [-0.5, 1.2], [0.0, 0.0]])
    occ_xy = g.cell_to_world(*np.nonzero(g.occupied)[::-1])
    brute = np.min(np.hypot(pts[:, None, 0] - occ_xy[None, :, 0], pts[:, None, 1] - occ_xy[None, :, 1]), axis=1)
    np.testing.assert_allclose(g.distance.distance_at(pts), brute, atol=0.04)
    assert g.distance.distance_at(np.array([[5.0, 5.0]]))[0] == 0.0  # outside reads as blocked
    assert g.inflated(0.1).sum() > g.occupied.sum()


def test_save_load_roundtrip_and_row_flip(tmp_path):
    g = box_grid()
    unk = np.zeros(g.shape, bool)
    unk[0, :5] = True
    g = OccupancyGrid(g.occupied, g.resolution, g.origin, unknown=unk)
    save_map(g, tmp_path / "m.yaml")
    h = load_map(tmp_path / "m.yaml")
    assert np.array_equal(h.occupied, g.occupied) and np.array_equal(h.unknown, g.unknown)
    assert h.origin == g.origin and h.resolution == pytest.approx(0.05)
    assert h.blocked[0, 0] and not load_map(tmp_path / "m.yaml", unknown_is_occupied=False).blocked[0, 0]


def test_ascii_p2_and_errors(tmp_path):
    (tmp_path / "a.pgm").write_text("P2\n# comment\n3 2\n255\n0 254 205\n254 254 254\n")
    (tmp_path / "a.yaml").write_text("image: a.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\n"
                                      "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    g = load_map(tmp_path / "a.yaml")
    assert g.occupied[1, 0] and g.unknown[1, 2] and not g.occupied[0].any()
    (tmp_path / "t.pgm").write_bytes(b"P5\n10 10\n255\n" + bytes(50))
    (tmp_path / "t.yaml").write_text("image: t.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(MapError, match="truncated"):
        load_map(tmp_path / "t.yaml")
    (tmp_path / "r.yaml").write_text("image: a.pgm\nresolution: -1\norigin: [0, 0, 0]\n")
    with pytest.raises(MapError, match="resolution"):
        load_map(tmp_path / "r.yaml")
    with pytest.raises(MapError, match="no such map"):
        load_map(tmp_path / "missing.yaml")
    assert math.isfinite(g.distance.values.max())
