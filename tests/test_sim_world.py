"""World physics: encoders, motor lag and saturation, collisions, skewed scans."""

import math

import numpy as np
import pytest

from robotnav.core.types import Pose2D
from robotnav.maps.generate import Canvas
from robotnav.sim.obstacles import Obstacle
from robotnav.sim.params import SimParams
from robotnav.sim.world import RobotSpec, World

SPEC = RobotSpec(0.18, "mecanum", 0.0485, 0.095, 0.105, 30.0, 1320)


def _grid():
    return Canvas(6.0, 4.0, 0.05).border(0.1).grid()


def _world(start=None, **kw):
    start = Pose2D(1.0, 2.0, 0.0) if start is None else start
    params = kw.pop("params", SimParams(wheel_slip_std=0.0))
    return World(_grid(), SPEC, start, params=params, rng=np.random.default_rng(1), **kw)


def test_encoder_counts_integrate_to_the_distance_driven():
    w = _world()
    w.set_wheel_command([8.0] * 4)  # straight ahead
    for _ in range(200):  # 2 s
        w.step()
    dist = w.pose.x - 1.0
    counts = np.array(w.encoder_counts())
    from_counts = counts / SPEC.encoder_counts_per_rev * 2 * math.pi * SPEC.wheel_radius_m
    one_count = 2 * math.pi * SPEC.wheel_radius_m / SPEC.encoder_counts_per_rev
    assert dist > 0.5
    np.testing.assert_allclose(from_counts, dist, atol=one_count)
    assert abs(w.pose.y - 2.0) < 1e-9


def test_slip_makes_ground_motion_differ_from_the_encoders():
    w = _world(params=SimParams(wheel_slip_std=0.1))
    w.set_wheel_command([8.0] * 4)
    for _ in range(200):
        w.step()
    counts = np.array(w.encoder_counts())
    from_counts = counts.mean() / SPEC.encoder_counts_per_rev * 2 * math.pi * SPEC.wheel_radius_m
    assert abs(from_counts - (w.pose.x - 1.0)) > 0.002


def test_wheels_lag_saturate_and_respect_the_acceleration_limit():
    p = SimParams(wheel_slip_std=0.0, motor_time_constant_s=0.05, max_wheel_accel_radps2=40.0)
    w = _world(params=p)
    w.set_wheel_command([100.0, -100.0, 5.0, 0.0])  # beyond the 30 rad/s limit on two wheels
    w.step()
    assert max(abs(v) for v in w.wheel_speeds_radps) <= 40.0 * w.dt_s + 1e-12
    for _ in range(300):
        w.step()
    sp = w.wheel_speeds_radps
    assert sp[0] == pytest.approx(30.0) and sp[1] == pytest.approx(-30.0)
    assert sp[2] == pytest.approx(5.0, abs=1e-6) and sp[3] == 0.0


def test_driving_into_a_wall_stops_the_robot_and_records_a_collision():
    w = _world(start=Pose2D(5.0, 2.0, 0.0))  # east wall at x = 5.9
    w.set_wheel_command([10.0] * 4)
    for _ in range(300):
        w.step()
    assert len(w.collisions) == 1
    ev = w.collisions[0]
    assert ev.what == "map" and 5.0 < ev.x_m < 5.9 and ev.t_s > 0
    assert w.pose.x + SPEC.footprint_radius_m <= 5.9 + 1e-3  # it did not go through
    assert w.pose.x + SPEC.footprint_radius_m > 5.9 - 0.01  # and it got there
    assert w.body_twist == (0.0, 0.0, 0.0)
    assert w.min_clearance_m <= 0.0
    # backing off and driving in again is a second collision
    w.set_wheel_command([-10.0] * 4)
    for _ in range(100):
        w.step()
    w.set_wheel_command([10.0] * 4)
    for _ in range(200):
        w.step()
    assert len(w.collisions) == 2


def test_a_static_addition_and_a_moving_obstacle_are_hit_and_named():
    box = Obstacle("box", [[3.0, 2.0]], half_x_m=0.2, half_y_m=0.5)
    w = _world(static_additions=[box])
    assert not w.static_map.occupied[40, 60] and w.grid.occupied[40, 60]  # world only, not map
    w.set_wheel_command([10.0] * 4)
    for _ in range(500):
        w.step()
    assert [e.what for e in w.collisions] == ["static_addition 0"]
    walker = Obstacle("circle", [[1.0, 3.5], [1.0, 0.5]], radius_m=0.25, speed_mps=1.0)
    w2 = _world(obstacles=[walker])  # the robot stands still; the walker runs into it
    for _ in range(300):
        w2.step()
    assert len(w2.collisions) == 1 and w2.collisions[0].what == "obstacle 0 (circle)"


def test_scan_beams_are_cast_from_the_pose_at_their_own_time():
    w = _world(start=Pose2D(1.0, 2.0, 0.0))
    w.set_wheel_command([10.0] * 4)
    for _ in range(100):
        w.step()
    t1 = w.t
    times = np.array([t1 - 0.5, t1])
    r = w.scan(times, np.zeros(2), Pose2D(), 12.0)  # both beams straight ahead at the east wall
    x_then, _, _ = w.poses_at(times)
    np.testing.assert_allclose(r, 5.9 - x_then, atol=1e-9)
    assert r[0] - r[1] > 0.1  # the robot moved between the two beams


def test_moving_obstacle_modes():
    pp = Obstacle("circle", [[0, 0], [2, 0]], radius_m=0.1, speed_mps=1.0, mode="pingpong",
                  start_delay_s=1.0)
    assert pp.position(0.5) == (0.0, 0.0)
    assert pp.position(2.0) == pytest.approx((1.0, 0.0))
    assert pp.position(4.0) == pytest.approx((1.0, 0.0))  # on its way back
    loop = Obstacle("box", [[0, 0], [1, 0], [1, 1]], half_x_m=0.1, half_y_m=0.1, speed_mps=1.0,
                    mode="loop")
    assert loop.position(2.0 + math.sqrt(2.0) + 0.25) == pytest.approx((0.25, 0.0))  # round again
    once = Obstacle("circle", [[0, 0], [1, 0]], radius_m=0.1, speed_mps=1.0, mode="once")
    assert once.position(10.0) == (1.0, 0.0)
    xs, ys = pp.positions(np.array([0.5, 2.0, 4.0]))
    np.testing.assert_allclose(xs, [0.0, 1.0, 1.0])
