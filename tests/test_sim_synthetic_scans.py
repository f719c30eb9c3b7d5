"""Scans from prescribed poses (no physics) are the simulator's scans: one world, one caster."""

import math

import numpy as np
import pytest

from robotnav.core.types import Pose2D, Twist2D
from robotnav.sim import scene as sim
from robotnav.sim.params import SimParams
from robotnav.sim.raycast import reference_ranges
from robotnav.sim.synthetic_scans import LidarModel, scan_along, scan_from, true_ranges_along
from robotnav.sim.trajectories import ConstantTwist, Still, TwistProfile
from robotnav.sim.world import RobotSpec, World

SPEC = RobotSpec(0.18, "mecanum", 0.0485, 0.095, 0.105, 30.0, 1320)
LIDAR = LidarModel(beams=360, mount=Pose2D(0.08, 0.02, 0.1)).noiseless()


def _scene():
    static = sim.room(6.0, 5.0, boxes=[(4.5, 1.0, 0.4, 0.6)])
    return sim.Scene(static, [sim.box(1.5, 3.8, 0.5, 0.3)],
                     [sim.walker(4.0, 4.0, -0.8, -0.5, 0.25), sim.pacer((1.0, 1.0), (3.0, 1.2), 0.6)])


def test_a_scan_from_a_still_pose_is_the_worlds_scan_of_the_same_truth():
    scene = _scene()
    start = Pose2D(2.7, 2.6, 0.4)
    world = World(scene.static_map, SPEC, start, static_additions=scene.additions,
                  obstacles=scene.obstacles.obstacles, params=SimParams(wheel_slip_std=0.0))
    for _ in range(40):  # no wheel command: the robot stands still while the shapes move
        world.step()
    stamp = 0.2
    times = stamp + LIDAR.time_offsets()
    from_world = world.scan(times, LIDAR.angles(), LIDAR.mount, LIDAR.range_max_m)
    from_pose = true_ranges_along(scene, stamp, Still(start), LIDAR)
    assert np.isfinite(from_pose).all()
    np.testing.assert_allclose(from_pose, from_world, rtol=0, atol=1e-9)
    # and the moving shapes were seen, at their place at each beam's time
    static_only = true_ranges_along(sim.Scene(scene.grid), stamp, Still(start), LIDAR)
    assert np.count_nonzero(from_pose < static_only - 0.05) > 10


@pytest.mark.parametrize("twist", [Twist2D(0.4, 0.0, 1.5), Twist2D(0.2, -0.3, -2.0)])
def test_each_beam_is_cast_from_the_pose_at_its_own_time(twist):
    scene = sim.Scene(sim.room(6.0, 5.0, boxes=[(4.5, 1.0, 0.4, 0.6)]))
    start = Pose2D(2.0, 2.5, -0.3)
    scan = scan_from(scene, 3.0, start, twist, LIDAR)
    # the reference: every beam walked cell by cell from the exact arc pose at its time
    poses = ConstantTwist(start, twist, 3.0).pose_array(3.0 + scan.time_offsets)
    m = LIDAR.mount
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    origins = np.stack([poses[:, 0] + c * m.x - s * m.y, poses[:, 1] + s * m.x + c * m.y], -1)
    g = scene.grid
    ref = reference_ranges(g.blocked, g.resolution, (g.origin.x, g.origin.y), origins,
                           poses[:, 2] + m.yaw + scan.angles, LIDAR.range_max_m)
    np.testing.assert_allclose(scan.ranges, ref, atol=2e-3)  # pose interpolation between beams
    # a scan taken as if standing at the start would be far off: the motion is in the scan
    still = scan_from(scene, 3.0, start, lidar=LIDAR)
    assert np.max(np.abs(still.ranges - ref)) > 0.2
    assert scan.stamp == 3.0 and scan.mount == m
    assert scan.time_offsets[-1] == pytest.approx(0.1 * (1 - 1 / LIDAR.beams))


def test_the_measurement_model_noise_dropouts_and_limits():
    scene = sim.Scene(sim.room(6.0, 5.0))
    pose = Pose2D(0.28, 2.5, math.pi)  # facing the west wall 0.18 m away
    model = LidarModel(beams=720, range_min_m=0.25, range_max_m=4.0, range_noise_frac=0.02,
                       dropout_prob=0.1)
    truth = true_ranges_along(scene, 0.0, Still(pose), model)
    scan = scan_along(scene, 0.0, Still(pose), model, np.random.default_rng(3))
    r = scan.ranges
    dropped = np.isnan(r)
    assert 0.06 < dropped.mean() < 0.14
    near = ~dropped & (truth < 0.2)  # (within 0.25 m even with the noise)
    far = ~dropped & ~np.isfinite(truth)
    assert near.any() and far.any()
    assert (r[near] == 0.0).all()          # too close: no distance
    assert np.isinf(r[far]).all()          # nothing within range_max
    ok = ~dropped & np.isfinite(truth) & (truth > 0.3) & (truth < 3.5)
    rel = r[ok] / truth[ok] - 1.0
    assert 0.015 < rel.std() < 0.025 and abs(rel.mean()) < 0.005
    exact = scan_along(scene, 0.0, Still(pose), model.noiseless())
    hit = np.isfinite(truth) & (truth >= 0.25)
    np.testing.assert_array_equal(exact.ranges[hit], truth[hit])


def test_walkers_and_pacers_move_as_described():
    w = sim.walker(1.0, 2.0, 0.5, -0.25, 0.2)
    for t in (0.5, 1.0, 7.5):
        assert w.position(t) == pytest.approx((1.0 + 0.5 * t, 2.0 - 0.25 * t))
        assert w.velocity(t) == pytest.approx((0.5, -0.25))
    p = sim.pacer((0.0, 0.0), (2.0, 0.0), 0.5)
    assert p.position(2.0) == pytest.approx((1.0, 0.0))
    assert p.position(4.0) == pytest.approx((2.0, 0.0))   # turns round at b
    assert p.position(6.0) == pytest.approx((1.0, 0.0))
    assert p.velocity(5.0) == pytest.approx((-0.5, 0.0))
    assert p.position(8.0) == pytest.approx((0.0, 0.0))
    assert sim.pacer((1.0, 1.0), (1.0, 1.0), 0.5).velocity(3.0) == (0.0, 0.0)


def test_a_trajectory_profile_starts_and_ends_at_rest_on_the_exact_path():
    traj = TwistProfile(Pose2D(1.0, 1.0, 0.5), (0.4, 0.1, 0.6), ramp_s=0.5, cruise_s=2.0)
    assert traj.twist_array(0.0) == pytest.approx([0.0, 0.0, 0.0])
    assert traj.twist_array(1.5) == pytest.approx([0.4, 0.1, 0.6])
    assert traj.twist_array(3.5) == pytest.approx([0.0, 0.0, 0.0])
    # in cruise the pose advances by the exact arc of the twist
    a, b = traj.pose_array(1.0), traj.pose_array(2.0)
    arc = ConstantTwist(Pose2D(*a), Twist2D(0.4, 0.1, 0.6)).pose_array(1.0)
    np.testing.assert_allclose(b, arc, atol=1e-12)
