"""The navigator's compiled lookups give the numpy answers exactly: arc-length points along a path
(``LocalGoalSelector.points_at``) and the passing policy's room probe (``PassingPolicy._room``)."""

import numpy as np
import pytest

from robotnav.core.types import Path, Pose2D
from robotnav.maps.grid import DistanceField, OccupancyGrid
from robotnav.navigation.local_goal import LocalGoalSelector
from robotnav.navigation.params import PassingParams
from robotnav.navigation.passing import PassingPolicy


def _wiggly_path(rng, n=60):
    xy = np.cumsum(rng.uniform(-0.1, 0.3, (n, 2)), axis=0) + 1.0
    xy[5] = xy[4]  # a zero-length segment
    return Path(xy, key_points=xy[[0, -1]])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_points_at_is_point_at_for_every_arc_length_including_beyond_the_ends(seed):
    rng = np.random.default_rng(seed)
    sel = LocalGoalSelector(_wiggly_path(rng), 1.0, 0.3)
    s = np.concatenate([rng.uniform(-1.0, sel._cum[-1] + 1.0, 200), sel._cum, [0.0, sel._cum[-1]]])
    got = sel.points_at(s)
    want = np.array([sel.point_at_numpy(float(v)) for v in s])
    assert got.shape == (len(s), 2)
    assert np.array_equal(got, want)
    assert np.array_equal(np.array([sel.point_at(float(v)) for v in s]), want)  # the compiled scalar lookup


class _NumpyOnly:
    """The same field seen only through ``distance_at``: the passing policy's numpy path."""

    def __init__(self, field):
        self._f = field

    def distance_at(self, xy):
        return self._f.distance_at(xy)


def _cluttered(rng, yaw=0.0):
    occ = rng.random((90, 120)) < 0.004
    occ[:, :3] = occ[:, -3:] = True
    g = OccupancyGrid(occ, 0.05, origin=Pose2D(-0.3, 0.2, yaw))
    return g.distance


@pytest.mark.parametrize("seed,yaw", [(0, 0.0), (1, 0.0), (2, 0.3), (3, -0.2)])
def test_the_compiled_room_probe_equals_the_numpy_probe(seed, yaw):
    rng = np.random.default_rng(seed)
    field = _cluttered(rng, yaw)
    assert isinstance(field, DistanceField)
    pol = PassingPolicy(PassingParams(), 0.18)
    answers = set()
    for _ in range(40):
        sel = LocalGoalSelector(_wiggly_path(rng, 30), 1.0, 0.3)
        s0 = float(rng.uniform(0.0, sel._cum[-1]))
        ang = rng.uniform(-np.pi, np.pi)
        n = np.array([np.cos(ang), np.sin(ang)])
        for side in (-1.0, 1.0):
            ahead = float(rng.uniform(0.0, 3.0))
            got = pol._room(sel, s0, ahead, n, side, field)
            want = pol._room(sel, s0, ahead, n, side, _NumpyOnly(field))
            assert got == want
            answers.add(got)
    assert len(answers) > 5  # the cases span free, partly blocked and blocked probes


def _project_numpy(sel, xy):
    """The projection as numpy array operations (what the kernel must equal)."""
    pts = sel.points
    a = pts[:-1]
    d = pts[1:] - a
    L2 = np.maximum(sel._seg_len ** 2, 1e-12)
    t = np.clip(((xy - a) * d).sum(axis=1) / L2, 0.0, 1.0)
    dist = np.hypot(*((a + d * t[:, None]) - xy).T)
    window = (sel._cum[:-1] + t * sel._seg_len) >= sel._s - sel.lookbehind_m
    dist_w = np.where(window, dist, np.inf)
    i = int(np.argmin(dist_w))
    return float(sel._cum[i] + t[i] * sel._seg_len[i]), float(dist_w[i])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_compiled_projection_equals_the_numpy_one_with_the_lookbehind_window(seed):
    rng = np.random.default_rng(seed)
    loop = np.array([[1.0, 1.0], [4.0, 1.0], [4.0, 3.0], [1.0, 3.0], [1.0, 1.05], [4.0, 1.05]])
    paths = [_wiggly_path(rng), Path(loop, key_points=loop[[0, -1]])]  # a loop passes itself
    for path in paths:
        sel = LocalGoalSelector(path, 1.0, 0.3, lookbehind_m=0.5)
        for progress in (0.0, 2.0, 7.5, 1e9):
            sel._s = progress
            for xy in rng.uniform(0.0, 8.0, (60, 2)):
                assert sel._project(xy) == _project_numpy(sel, xy)


@pytest.mark.parametrize("seed,yaw", [(4, 0.0), (5, 0.25)])
def test_the_compiled_keep_right_probe_equals_the_numpy_one(seed, yaw):
    rng = np.random.default_rng(seed)
    occ = np.zeros((60, 160), bool)
    occ[:18, :] = occ[-18:, :] = True  # a corridor 1.2 m wide, narrowed by random boxes
    for _ in range(8):
        x, y = rng.integers(10, 150), rng.choice([18, 19, 36, 38])
        occ[y:y + rng.integers(1, 6), x:x + rng.integers(2, 12)] = True
    field = OccupancyGrid(occ, 0.05, origin=Pose2D(0.0, 0.0, yaw)).distance
    pol = PassingPolicy(PassingParams(narrow_width_m=2.5), 0.18)
    offsets = set()
    for _ in range(40):
        xy = np.cumsum(rng.uniform(0.0, 0.3, (30, 2)) * [1.0, 0.05], axis=0) + [0.5, rng.uniform(1.1, 1.9)]
        c, s_ = np.cos(yaw), np.sin(yaw)
        xy = xy @ np.array([[c, s_], [-s_, c]])  # along the (rotated) corridor
        sel = LocalGoalSelector(Path(xy, key_points=xy[[0, -1]]), 1.0, 0.3)
        sel.update(xy[int(rng.integers(0, 10))])
        local = xy[-1]
        got = pol.adjust(xy[0], sel, local, 0.5, (), field)
        want = pol.adjust(xy[0], sel, local, 0.5, (), _NumpyOnly(field))
        assert np.array_equal(got.local_goal, want.local_goal)
        assert (got.offset_m, got.passing, got.speed_limit_mps) == (want.offset_m, want.passing, want.speed_limit_mps)
        offsets.add(got.offset_m)
    assert len(offsets) > 3  # free, kept-right and squeezed cases


def test_key_point_arcs_are_the_numpy_argmin_bit_for_bit():
    """Each key point's arc length along the dense path (its nearest path point, the first of
    equals, as np.argmin picks it), on random paths whose key points lie on, beside and
    between path points (ties included)."""
    from robotnav.navigation import _path_kernels

    rng = np.random.default_rng(8)
    for _ in range(40):
        n = int(rng.integers(2, 200))
        pts = np.cumsum(rng.normal(0, 0.05, (n, 2)), axis=0)
        if rng.random() < 0.3:
            pts[n // 2:] = pts[n // 2]  # a repeated point: equal distances
        pts.setflags(write=False)
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        kps = np.vstack([pts[[0, -1]], pts[rng.integers(0, n, 3)] + rng.normal(0, 0.02, (3, 2))])
        want = np.array([cum[int(np.argmin(np.hypot(*(pts - k).T)))] for k in kps])
        assert np.array_equal(_path_kernels.key_point_arcs(pts, cum, kps), want)
    # equidistant from two path points of different arc lengths: the first wins
    pts = np.array([[0.0, 0.0], [2.0, 0.0]])
    pts.setflags(write=False)
    assert _path_kernels.key_point_arcs(pts, np.array([0.0, 2.0]), np.array([[1.0, 3.0]])).tolist() == [0.0]
