"""Perception's compiled per-scan kernels give the numpy formulations' results bit for bit
(references in tests/perception_reference.py), on random inputs."""

import math

import numpy as np
import pytest
from scipy import ndimage

from robotnav.core.types import Pose2D
from robotnav.maps.grid import DistanceField
from robotnav.perception import _scan_kernels as k
from robotnav.perception import explain
from robotnav.perception.clusters import find_clusters
from robotnav.perception.local_layer import LocalLayer
from robotnav.perception.params import PerceptionParams
from tests import perception_reference as ref


def _field(rng, yaw=None):
    h, w = rng.integers(20, 60, size=2)
    values = rng.random((h, w)) * rng.uniform(0.2, 2.0)
    values[rng.random((h, w)) < 0.05] = 0.0
    origin = Pose2D(rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-math.pi, math.pi) if yaw is None else yaw)
    return DistanceField(values, rng.choice([0.05, 0.1]), origin)


def _points_over(rng, field, n):
    """Points over the field and a margin around it (outside reads 0), some exactly on cell edges."""
    h, w = field.values.shape
    local = np.stack([rng.uniform(-0.2 * w, 1.2 * w, n), rng.uniform(-0.2 * h, 1.2 * h, n)], -1)
    local[: n // 4] = np.round(local[: n // 4] * 2) / 2  # cell centres and edges
    return field.origin.transform_points(local * field.resolution)


@pytest.mark.parametrize("seed", range(12))
def test_distance_at_is_the_fields_lookup(seed):
    rng = np.random.default_rng(seed)
    field = _field(rng, yaw=0.0 if seed % 2 else None)
    xy = _points_over(rng, field, 600)
    assert np.array_equal(k.distance_at(field, xy), field.distance_at(xy))
    grid_xy = xy.reshape(20, 30, 2)  # any leading shape
    assert np.array_equal(k.distance_at(field, grid_xy), field.distance_at(grid_xy))


@pytest.mark.parametrize("seed", range(12))
def test_explained_turned_is_the_numpy_formulation(seed):
    rng = np.random.default_rng(seed)
    field = _field(rng, yaw=0.0 if seed % 3 else None)
    pts = _points_over(rng, field, 400)
    sensor = pts[rng.integers(len(pts))] + rng.normal(0, 0.3, 2)
    rel = pts - sensor
    u = rel / np.maximum(np.hypot(*rel.T), 1e-9)[:, None]
    tol = math.radians(rng.uniform(0.5, 5))
    steps = int(rng.integers(1, 9))
    angles = np.linspace(tol / steps, tol, steps)
    angles = np.concatenate([angles, -angles])
    thr = rng.uniform(0.02, 0.2) + rng.uniform(0, 0.02) * np.hypot(*rel.T)
    along = np.asarray(explain._ALONG_M)
    new = k.explained_turned(field, pts, sensor, angles, u, along, thr)
    assert np.array_equal(new, ref.explained_turned(field, pts, sensor, angles, u, along, thr))
    assert 0 < new.sum() < new.size  # both outcomes were tested


@pytest.mark.parametrize("seed", range(10))
def test_label8_numbers_components_as_scipy_does(seed):
    rng = np.random.default_rng(seed)
    raster = rng.random(tuple(rng.integers(5, 50, size=2))) < rng.uniform(0.05, 0.6)
    labels, n = k._label8(raster)
    want, n_want = ndimage.label(raster, structure=np.ones((3, 3), bool))
    assert n == n_want and np.array_equal(labels, want)


def _scene(rng):
    """A scan-like point set: a wall (explained), blobs (people, boxes), some near the wall, and
    loose points; the sensor somewhere in front."""
    parts, unx = [], []
    wall = np.stack([np.linspace(-3, 3, 120), np.full(120, 2.0)], -1) + rng.normal(0, 0.005, (120, 2))
    parts.append(wall)
    unx.append(np.zeros(120, bool))
    for _ in range(rng.integers(1, 6)):
        c = rng.uniform([-2.5, -1.0], [2.5, 1.95])
        m = rng.integers(1, 25)
        a = rng.uniform(0, 2 * math.pi, m)
        parts.append(c + rng.uniform(0.05, 0.3) * np.stack([np.cos(a), np.sin(a)], -1))
        unx.append(rng.random(m) < 0.9)
    loose = rng.uniform([-3, -1], [3, 2], (rng.integers(0, 15), 2))
    parts.append(loose)
    unx.append(rng.random(len(loose)) < 0.5)
    pts = np.concatenate(parts)
    u = np.concatenate(unx)
    u[rng.integers(len(u))] = True
    d_map = np.abs(pts[:, 1] - 2.0) + rng.random(len(pts)) * 0.05
    return pts, u, np.array([rng.uniform(-1, 1), rng.uniform(-2.5, -1.5)]), d_map


def _same_clusters(a, b):
    assert (a.attached, a.small, len(a.clusters)) == (b.attached, b.small, len(b.clusters))
    for c, d in zip(a.clusters, b.clusters, strict=True):
        for f in ("centre", "centroid", "los"):
            assert np.array_equal(getattr(c, f), getattr(d, f)), f
        for f in ("radius", "count", "dt", "range_m", "clipped"):
            assert getattr(c, f) == getattr(d, f), f


@pytest.mark.parametrize("seed", range(30))
def test_find_clusters_is_the_numpy_formulation(seed):
    rng = np.random.default_rng(seed)
    pts, unx, sensor, d_map = _scene(rng)
    dt = -rng.random(len(pts)) * 0.1
    inc = math.radians(rng.choice([0.5, 1.0]))
    link, min_pts = rng.choice([0.1, 0.15, 0.3]), int(rng.integers(1, 5))
    for dm, t in ((d_map, dt), (None, None)):
        _same_clusters(find_clusters(pts, unx, sensor, inc, link, min_pts, t, dm),
                       ref.find_clusters(pts, unx, sensor, inc, link, min_pts, t, dm))


def test_find_clusters_reference_cases_cover_what_they_must():
    """The random scenes above keep, drop (attached, small) and clip clusters."""
    seen = {"kept": 0, "attached": 0, "small": 0, "clipped": 0}
    for seed in range(30):
        rng = np.random.default_rng(seed)
        pts, unx, sensor, d_map = _scene(rng)
        rng.random(len(pts))
        inc = math.radians(rng.choice([0.5, 1.0]))
        link, min_pts = rng.choice([0.1, 0.15, 0.3]), int(rng.integers(1, 5))
        r = ref.find_clusters(pts, unx, sensor, inc, link, min_pts, None, d_map)
        seen["kept"] += len(r.clusters)
        seen["attached"] += r.attached
        seen["small"] += r.small
        seen["clipped"] += sum(c.clipped for c in r.clusters)
    assert all(v > 0 for v in seen.values()), seen


@pytest.mark.parametrize("seed", range(6))
def test_layer_update_is_the_numpy_formulation(seed):
    rng = np.random.default_rng(seed)
    p = PerceptionParams(local_size_m=3.0, unseen_decay_s=float(rng.choice([0.0, 10.0])))
    frame = Pose2D(0.3, -0.2, 0.4) if seed % 2 else Pose2D()
    new, old = LocalLayer(p, frame), LocalLayer(p, frame)
    t, pose = 0.0, np.array([0.0, 0.0])
    blobs = rng.uniform(-1.2, 1.2, (4, 2))
    for step in range(25):
        t += 0.1
        pose = pose + rng.normal(0, 0.03, 2)
        n = 360
        a = np.linspace(-math.pi, math.pi, n, endpoint=False) + rng.normal(0, 1e-3, n)
        r = rng.uniform(0.8, 1.4, n)
        if step < 12:  # objects that then go away (cleared)
            for b in blobs:
                near = np.abs(np.angle(np.exp(1j * (a - math.atan2(*(b - pose)[::-1]))))) < 0.1
                r[near] = np.minimum(r[near], np.hypot(*(b - pose)))
        keep = rng.random(n) > 0.05  # dropped beams
        pts = pose + r[keep, None] * np.stack([np.cos(a[keep]), np.sin(a[keep])], -1)
        mark = rng.random(len(pts)) < 0.7
        new.update(t, pts, mark, pose, math.radians(1.0))
        ref.layer_update(old, t, pts, mark, pose, math.radians(1.0))
        assert np.array_equal(new.log_odds, old.log_odds)
        assert np.array_equal(new.occupied(), old.occupied()) and new.version == old.version
    assert 0 < new.version


@pytest.mark.parametrize("seed", range(6))
def test_map_points_are_scan_to_points_and_the_numpy_masks_bit_for_bit(seed):
    """One compiled pass (``scan_to_map_points``) against ``scan_to_points`` (numpy), the field's
    lookup and the masks perception took of them: turning and straight, a rotated mount and map,
    invalid beams, self-hits, points off the map."""
    from robotnav.core.types import BeamTrig, LaserScan, Twist2D
    from robotnav.perception.scan_points import scan_to_map_points, scan_to_points

    rng = np.random.default_rng(seed)
    field = _field(rng, yaw=0.0 if seed % 2 else None)
    n = int(rng.integers(200, 720))
    ranges = rng.uniform(0.05, 6.0, n)
    ranges[rng.random(n) < 0.1] = np.nan
    ranges[:5] = 0.06  # self-hits, whichever way they point
    scan = LaserScan(float(rng.uniform(0, 100)), np.linspace(-math.pi, math.pi, n, endpoint=False),
                     ranges, np.linspace(0.0, 0.1, n), mount=Pose2D(0.1, -0.02, float(rng.uniform(-3, 3))))
    o = field.origin
    pose = Pose2D(o.x + rng.uniform(0, 3), o.y + rng.uniform(0, 3), float(rng.uniform(-math.pi, math.pi)))
    trig, seen = BeamTrig(), set()
    for twist in (Twist2D(0.3, -0.1, 0.8), Twist2D(0.4, 0.1, 0.0), Twist2D(0.3, 0.2, -2e-10)):
        for pose_at in ("end", "start"):
            mp = scan_to_map_points(scan, pose, twist, field, pose_at, trig, 0.2, 0.1, 0.02, 3.0)
            sp = scan_to_points(scan, pose, twist, pose_at)
            d_map = field.distance_at(sp.points_map)
            real = np.hypot(sp.points_base[:, 0], sp.points_base[:, 1]) > 0.2
            for name in ("points_base", "points_map", "ranges", "beam_index", "dt", "sensor_map"):
                assert np.array_equal(getattr(mp.points, name), getattr(sp, name)), name
            assert (mp.points.t_ref, mp.points.invalid_count, mp.points.angle_increment) == (
                sp.t_ref, sp.invalid_count, sp.angle_increment)
            assert np.array_equal(mp.d_map, d_map)
            assert np.array_equal(mp.real, real)
            assert np.array_equal(mp.mark, real & (d_map > 0.1 + 0.02 * sp.ranges))
            assert np.array_equal(mp.near, real & (sp.ranges <= 3.0))
            seen.update({("real", bool(v)) for v in mp.real} | {("mark", bool(v)) for v in mp.mark})
    assert len(seen) == 4  # both values of both masks occur
