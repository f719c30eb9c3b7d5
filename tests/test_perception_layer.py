"""The local obstacle layer and the costmap: objects not on the map appear, and go when taken away."""

import numpy as np
import pytest

from robotnav.control.kinematics import integrate_twist
from robotnav.core.types import ZERO_TWIST, Pose2D, Twist2D
from robotnav.perception.params import PerceptionParams
from robotnav.perception.perception import Perception
from robotnav.sim import scene as sim
from robotnav.sim.synthetic_scans import LidarModel, scan_from

BOX_C, BOX_S = (6.0, 4.0), (0.5, 0.5)  # ten cells a side

NOISELESS = LidarModel().noiseless()


def _box_cells(grid, margin_m=0.05):
    xy = grid.cell_to_world(*np.meshgrid(np.arange(grid.shape[1]), np.arange(grid.shape[0])))
    return (np.abs(xy[..., 0] - BOX_C[0]) <= BOX_S[0] / 2 + margin_m) & \
           (np.abs(xy[..., 1] - BOX_C[1]) <= BOX_S[1] / 2 + margin_m)


def _added(perc, static):
    return perc.costmap().occupied & ~static.occupied


START = Pose2D(3.5, 4.2, 0.2)


def _run(perc, world, t0, n, pose=START, twist=ZERO_TWIST, rng=None):
    rng = np.random.default_rng(0) if rng is None else rng
    for k in range(n):
        scan = scan_from(world, t0 + 0.1 * k, pose, twist, rng=rng)
        perc.update(scan, integrate_twist(pose, twist, float(scan.time_offsets[-1])), twist)
        pose = integrate_twist(pose, twist, 0.1)
    return pose


def test_box_appears_in_costmap_then_clears_within_a_second():
    static = sim.room()
    world = sim.Scene(static, [sim.box(*BOX_C, *BOX_S)])
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    box = _box_cells(static)
    _run(perc, world, 0.0, 3)
    added = _added(perc, static)
    assert added[box].sum() >= 6                      # the visible faces are marked
    assert not added[~_box_cells(static, 0.2)].any()  # nothing else (walls are the map's)
    field = perc.costmap_field()
    assert field.distance_at(np.array([BOX_C[0] - 0.2, BOX_C[1]])) < 0.06
    assert not perc.costmap().is_free(np.array([BOX_C[0] - 0.25, BOX_C[1]]), 0.1)
    # the geometry is the static map's
    cm = perc.costmap()
    assert cm.shape == static.shape and cm.resolution == static.resolution and cm.origin == static.origin

    # take the box away: it must be gone within 10 scans (1 s at 10 Hz)
    cleared_after = None
    for k in range(10):
        _run(perc, sim.Scene(static), 1.0 + 0.1 * k, 1, rng=np.random.default_rng(k))
        if not _added(perc, static).any():
            cleared_after = k + 1
            break
    assert cleared_after is not None, "ghost obstacle left in the costmap after 1 s"
    assert perc.costmap_field().distance_at(np.array([BOX_C[0] - 0.2, BOX_C[1]])) > 0.5


def test_marks_stay_put_while_the_robot_drives_and_the_window_scrolls():
    static = sim.room()
    world = sim.Scene(static, [sim.box(*BOX_C, *BOX_S)])
    perc = Perception(PerceptionParams(local_size_m=6.0), static, footprint_radius_m=0.25)
    _run(perc, world, 0.0, 25, pose=Pose2D(2.0, 3.0, 0.0), twist=Twist2D(0.4, 0.1, 0.3))
    added = _added(perc, static)
    assert added[_box_cells(static)].sum() >= 6
    assert not added[~_box_cells(static, 0.2)].any()


def test_box_out_of_the_window_is_forgotten_and_clear_local_forgets_everything():
    static = sim.room()
    world = sim.Scene(static, [sim.box(*BOX_C, *BOX_S)])
    perc = Perception(PerceptionParams(local_size_m=4.0), static, footprint_radius_m=0.25)
    _run(perc, world, 0.0, 3, pose=Pose2D(4.5, 4.0, 0.0))
    assert _added(perc, static).any()
    perc.clear_local()
    assert not _added(perc, static).any()
    _run(perc, world, 1.0, 3, pose=Pose2D(4.5, 4.0, 0.0))
    assert _added(perc, static).any()
    # drive far away: the box scrolls out of the 4 m window
    _run(perc, world, 2.0, 1, pose=Pose2D(1.5, 1.5, 0.0))
    assert not _added(perc, static).any()


def test_walls_seen_as_mapped_never_rebuild_the_costmap():
    static = sim.room()
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    _run(perc, sim.Scene(static), 0.0, 10, pose=Pose2D(3.0, 3.0, 0.0), twist=Twist2D(0.3, 0.0, 0.4))
    assert perc.costmap() is static
    assert perc.stats()["costmap_rebuilds"] == 0
    assert perc.costmap_field() is static.distance


def test_costmap_is_rebuilt_only_when_the_layer_changed():
    static = sim.room()
    world = sim.Scene(static, [sim.box(*BOX_C, *BOX_S)])
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    _run(perc, world, 0.0, 5)
    first = perc.costmap()
    assert perc.costmap() is first and perc.costmap_field() is first.distance
    rebuilds = perc.stats()["costmap_rebuilds"]
    perc.costmap()
    assert perc.stats()["costmap_rebuilds"] == rebuilds


def test_self_hits_inside_the_footprint_are_ignored():
    static = sim.room()
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.3)
    pose = Pose2D(5.0, 4.0, 0.0)
    scan = scan_from(sim.Scene(static), 0.0, pose, lidar=NOISELESS)
    r = np.array(scan.ranges)
    r[100:140] = 0.22  # the robot's own mast, inside its footprint
    scan = type(scan)(stamp=scan.stamp, angles=scan.angles, ranges=r,
                      time_offsets=scan.time_offsets, mount=scan.mount)
    for _ in range(3):
        perc.update(scan, pose)
    assert perc.costmap() is static
    assert perc.stats()["points_self"] == 3 * 40


@pytest.mark.parametrize("res", [0.05, 0.025, 0.1])
def test_layer_resolution_may_differ_from_the_map(res):
    static = sim.room()
    world = sim.Scene(static, [sim.box(*BOX_C, *BOX_S)])
    perc = Perception(PerceptionParams(local_resolution_m=res), static, footprint_radius_m=0.25)
    _run(perc, world, 0.0, 3)
    added = _added(perc, static)
    assert added[_box_cells(static)].sum() >= 4
    assert not added[~_box_cells(static, 0.05 + res)].any()


def test_map_with_an_offset_origin():
    import dataclasses
    shift = np.array([-3.0, -2.0])
    static = sim.room(origin_xy=tuple(shift))
    world = sim.Scene(static, [sim.box(*np.add(BOX_C, shift), *BOX_S)])
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    _run(perc, world, 0.0, 3, pose=Pose2D(3.5 + shift[0], 4.2 + shift[1], 0.2))
    added = _added(perc, static)
    near = _box_cells(dataclasses.replace(static, origin=Pose2D()))  # same cells, unshifted test
    assert added[near].sum() >= 6
    assert not added[~_box_cells(dataclasses.replace(static, origin=Pose2D()), 0.2)].any()


def test_a_deferred_layer_update_gives_the_same_layer_and_costmap_once_applied():
    # the control loop puts a scan's layer update in the next cycle: until then the costmap is
    # the one before the scan; after, the same as an update made at once, bit for bit
    static = sim.room()
    world = sim.Scene(static, [sim.box(*BOX_C, *BOX_S)])
    now = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    later = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    pose, twist = START, Twist2D(0.3, 0.0, 0.2)
    for k in range(6):
        scan_a = scan_from(world, 0.1 * k, pose, twist, rng=rng_a)
        scan_b = scan_from(world, 0.1 * k, pose, twist, rng=rng_b)
        at_end = integrate_twist(pose, twist, float(scan_a.time_offsets[-1]))
        before = _added(now, static)
        out_a = now.update(scan_a, at_end, twist)
        out_b = later.update(scan_b, at_end, twist, defer_layer=True)
        np.testing.assert_array_equal(out_a.points_map, out_b.points_map)
        assert [t.position.tolist() for t in now.tracks()] == [t.position.tolist() for t in later.tracks()]
        np.testing.assert_array_equal(_added(later, static), before)  # the layer of the scan before
        if k != 4:  # (after scan 4: the next update applies it first)
            later.apply_deferred_layer()
            np.testing.assert_array_equal(_added(later, static), _added(now, static))
        pose = integrate_twist(pose, twist, 0.1)
    later.apply_deferred_layer()
    assert _added(now, static).sum() >= 6
    np.testing.assert_array_equal(now.layer.log_odds, later.layer.log_odds)
    np.testing.assert_array_equal(now.costmap().occupied, later.costmap().occupied)
    probe = np.array([[BOX_C[0] - 0.3, BOX_C[1]], [BOX_C[0], BOX_C[1] - 0.4], [2.0, 2.0]])
    np.testing.assert_array_equal(now.costmap_field().distance_at(probe), later.costmap_field().distance_at(probe))
    later.apply_deferred_layer()  # nothing left: a no-op
    np.testing.assert_array_equal(now.layer.log_odds, later.layer.log_odds)


def test_clear_local_drops_a_deferred_layer_update_too():
    static = sim.room()
    world = sim.Scene(static, [sim.box(*BOX_C, *BOX_S)])
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    _run(perc, world, 0.0, 3)
    assert _added(perc, static).any()
    scan = scan_from(world, 0.3, START, ZERO_TWIST, rng=np.random.default_rng(1))
    perc.update(scan, START, ZERO_TWIST, defer_layer=True)
    perc.clear_local()  # as after an update made at once: the box is forgotten
    perc.apply_deferred_layer()
    assert not _added(perc, static).any()
