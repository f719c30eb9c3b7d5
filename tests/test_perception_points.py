"""Scan → points: invalid beams, the mount offset, the pose, and de-skew by the robot's motion."""

import math

import numpy as np
import pytest

from robotnav.control.kinematics import integrate_twist
from robotnav.core.types import LaserScan, Pose2D, Twist2D
from robotnav.perception.params import PerceptionParams
from robotnav.perception.perception import Perception
from robotnav.perception.scan_points import reference_time, scan_to_points
from robotnav.sim import scene as sim
from robotnav.sim.synthetic_scans import LidarModel, scan_from

NOISELESS = LidarModel().noiseless()


def _scan(ranges, angles=None, mount=None, offsets=None):
    mount = Pose2D() if mount is None else mount
    ranges = np.asarray(ranges, dtype=float)
    n = ranges.size
    angles = np.linspace(-1.0, 1.0, n) if angles is None else np.asarray(angles, dtype=float)
    offsets = np.linspace(0.0, 0.05, n) if offsets is None else offsets
    return LaserScan(stamp=10.0, angles=angles, ranges=ranges, time_offsets=offsets,
                     range_min=0.15, range_max=12.0, mount=mount)


def test_invalid_ranges_are_dropped_and_counted():
    ranges = [1.0, np.nan, np.inf, 0.0, -1.0, 0.1, 12.5, -np.inf, 2.0, 12.0]
    sp = scan_to_points(_scan(ranges), Pose2D())
    assert sp.invalid_count == 7
    assert sorted(sp.ranges.tolist()) == [1.0, 2.0, 12.0]
    assert np.all(np.isfinite(sp.points_map)) and np.all(np.isfinite(sp.points_base))
    assert sp.beam_index.tolist() == [0, 8, 9]


def test_perception_survives_a_scan_of_only_invalid_beams():
    grid = sim.room()
    perc = Perception(PerceptionParams(), grid, footprint_radius_m=0.2)
    scan = _scan([np.nan, np.inf, 0.0, 0.0, -np.inf])
    out = perc.update(scan, Pose2D(5.0, 4.0, 0.0))
    assert out.invalid_count == 5 and out.points_map.shape == (0, 2) and out.clusters == []
    assert perc.stats()["points_invalid"] == 5
    assert perc.costmap() is grid  # nothing was added


def test_invalid_beams_never_mark_the_costmap():
    grid = sim.room()
    perc = Perception(PerceptionParams(), grid, footprint_radius_m=0.2)
    n = 720
    angles = -math.pi + np.arange(n) * 2 * math.pi / n
    ranges = np.tile([np.nan, np.inf, 0.0, 0.05], n // 4)  # 0.05 < range_min
    scan = LaserScan(stamp=0.0, angles=angles, ranges=ranges, time_offsets=np.zeros(n))
    for _ in range(5):
        perc.update(scan, Pose2D(5.0, 4.0, 0.0))
    assert np.array_equal(perc.costmap().occupied, grid.occupied)


def test_mount_offset_and_pose_place_points():
    mount = Pose2D(0.1, -0.05, math.pi)  # laser mounted backwards, ahead of the centre
    scan = _scan([2.0], angles=[0.0], mount=mount, offsets=np.zeros(1))
    sp = scan_to_points(scan, Pose2D(1.0, 2.0, math.pi / 2))
    np.testing.assert_allclose(sp.points_base, [[0.1 - 2.0, -0.05]], atol=1e-12)
    # base (-1.9, -0.05) rotated by +90 deg -> (0.05, -1.9), then shifted by (1, 2)
    np.testing.assert_allclose(sp.points_map, [[1.05, 0.1]], atol=1e-12)
    np.testing.assert_allclose(sp.sensor_map, [1.05, 2.1], atol=1e-12)


def _line_residual(pts):
    c = pts - pts.mean(axis=0)
    return float(np.linalg.svd(c, compute_uv=False)[-1] / math.sqrt(len(pts)))


@pytest.mark.parametrize("twist", [Twist2D(0.0, 0.0, 2.0), Twist2D(0.4, 0.2, -1.5)])
def test_deskew_straightens_a_wall_scanned_while_rotating(twist):
    world = sim.Scene(sim.room())
    start = Pose2D(4.0, 4.0, 0.3)
    scan = scan_from(world, 0.0, start, twist, lidar=NOISELESS)
    end = integrate_twist(start, twist, float(scan.time_offsets[-1]))
    assert reference_time(scan) == pytest.approx(scan.time_offsets[-1])

    def east_wall(sp):
        true = sp.points_map
        sel = (true[:, 0] > 9.0) & (np.abs(true[:, 1] - 4.0) < 3.0)
        return sp.points_map[sel], sp.points_base[sel]

    raw = scan_to_points(scan, end, Twist2D())          # motion ignored
    fixed = scan_to_points(scan, end, twist)             # de-skewed
    raw_map, _ = east_wall(raw)
    fixed_map, fixed_base = east_wall(fixed)
    assert len(fixed_map) > 100
    # the de-skewed wall is straight (in the robot frame too) and where the map has it
    assert _line_residual(fixed_base) < 0.02
    assert np.max(np.abs(fixed_map[:, 0] - 9.9)) < 0.04
    # ignoring the motion bends/shifts it by far more
    assert np.max(np.abs(raw_map[:, 0] - 9.9)) > 0.15


def test_deskew_with_pose_at_start():
    world = sim.Scene(sim.room())
    twist = Twist2D(0.0, 0.0, 2.0)
    start = Pose2D(4.0, 4.0, 0.0)
    scan = scan_from(world, 0.0, start, twist, lidar=NOISELESS)
    sp = scan_to_points(scan, start, twist, pose_at="start")
    assert sp.t_ref == scan.stamp
    wall = sp.points_map[(sp.points_map[:, 0] > 9.0) & (np.abs(sp.points_map[:, 1] - 4.0) < 3.0)]
    assert np.max(np.abs(wall[:, 0] - 9.9)) < 0.04


def test_kept_beam_trig_gives_the_endpoints_of_a_fresh_computation_when_the_angles_change():
    """A BeamTrig kept across scans (the localiser's and perception's) recomputes when a scan's
    beam angles differ from the last one's: the endpoints are those computed from scratch."""
    from robotnav.core.types import BeamTrig, LaserScan, Pose2D

    trig = BeamTrig()
    rng = np.random.default_rng(5)
    for n, shift in ((360, 0.0), (360, 0.0), (360, 0.01), (720, 0.0), (360, 0.0)):
        angles = np.linspace(-np.pi, np.pi, n, endpoint=False) + shift
        ranges = rng.uniform(0.2, 8.0, n)
        ranges[::17] = np.nan
        scan = LaserScan(1.0, angles, ranges, np.linspace(0.0, 0.1, n), mount=Pose2D(0.1, 0.02, 0.3))
        m = scan.valid_mask()
        for got, want in zip(scan.laser_xy(m, trig), scan.laser_xy(m), strict=True):
            assert np.array_equal(got, want)
