"""The simulated drivers: motor watchdog and reports, lidar scans, IMU samples; determinism."""

import math

import numpy as np
import pytest

from drivers.base import DriverDeps
from drivers.imu.sim import GRAVITY_MPS2, SimImu
from drivers.lidar.sim import SimLidar
from drivers.motors.sim import SimMotors
from drivers.registry import registry
from robotnav.core.clock import SimClock
from robotnav.core.types import Pose2D
from robotnav.maps.generate import Canvas
from robotnav.sim.params import SimParams
from robotnav.sim.world import RobotSpec, World

SPEC = RobotSpec(0.18, "mecanum", 0.0485, 0.095, 0.105, 30.0, 1320)


def _setup(start=None):
    start = Pose2D(2.0, 2.0, 0.0) if start is None else start
    grid = Canvas(6.0, 4.0, 0.05).border(0.1).grid()
    world = World(grid, SPEC, start, params=SimParams(wheel_slip_std=0.0),
                  rng=np.random.default_rng(0))
    return SimClock(), world


def _run(clock, world, seconds, each_step=None):
    for _ in range(int(round(seconds / world.dt_s))):
        clock.sleep_until(world.t + world.dt_s)
        world.step()
        if each_step:
            each_step()


def test_registry_names_the_sim_backends():
    assert registry("lidar").load("sim") is SimLidar
    assert registry("imu").load("sim") is SimImu
    assert registry("motors").load("sim") is SimMotors


def test_motor_watchdog_stops_the_wheels_and_commands_keep_them_going():
    clock, world = _setup()
    m = SimMotors(SimMotors.Params(watchdog_s=0.2), DriverDeps(clock, world=world))
    with m:
        m.command([5.0] * 4)
        _run(clock, world, 0.15)
        assert world.wheel_command == [5.0] * 4 and not m.watchdog_tripped
        _run(clock, world, 0.6)  # silence: the watchdog trips at 0.2 s and the wheels run down
        assert m.watchdog_tripped and m.counters()["watchdog_trips"] == 1
        assert world.wheel_command == [0.0] * 4
        assert all(abs(v) < 1e-3 for v in m.latest_state().wheel_speeds_radps)
        # commands every 0.1 s keep it alive
        for _ in range(10):
            m.command([5.0] * 4)
            _run(clock, world, 0.1)
        assert m.counters()["watchdog_trips"] == 1
        assert m.latest_state().wheel_speeds_radps == pytest.approx([5.0] * 4, abs=0.3)


def test_motor_reports_encoders_at_the_report_rate():
    clock, world = _setup()
    m = SimMotors(SimMotors.Params(report_rate_hz=50.0), DriverDeps(clock, world=world))
    stamps = []
    with m:
        m.command([6.0, 6.0, 6.0, 6.0])

        def grab():
            s = m.latest_state()
            if not stamps or s.stamp != stamps[-1]:
                stamps.append(s.stamp)
            if world.t % 0.1 < world.dt_s:
                m.command([6.0] * 4)

        _run(clock, world, 1.0, grab)
    assert len(stamps) == pytest.approx(50, abs=1)
    assert np.diff(stamps) == pytest.approx(0.02, abs=1e-9)
    st = m.latest_state()
    assert list(st.encoder_counts) == world.encoder_counts()


def test_lidar_scans_the_walls_with_noise_dropouts_and_the_mount():
    clock, world = _setup(Pose2D(2.0, 2.0, 0.0))
    p = SimLidar.Params(beams=360, rate_hz=10.0, range_noise_frac=0.01, dropout_prob=0.05,
                        mount_x_m=0.1, mount_yaw_rad=math.pi / 2)
    lidar = SimLidar(p, DriverDeps(clock, rng=np.random.default_rng(5), world=world))
    with lidar:
        assert lidar.latest_scan() is None
        _run(clock, world, 0.1)
        scan = lidar.latest_scan()
    assert scan is not None and len(scan) == 360 and scan.mount == Pose2D(0.1, 0.0, math.pi / 2)
    assert np.all(np.diff(scan.time_offsets) > 0) and scan.time_offsets[-1] < 0.1
    # beams mapped through the mount land on the walls of the 6 x 4 m room (inner faces 0.1 m in)
    pts = Pose2D(2.0, 2.0, 0.0).transform_points(scan.points_base())
    edge = np.minimum.reduce([np.abs(pts[:, 0] - 0.1), np.abs(pts[:, 0] - 5.9),
                              np.abs(pts[:, 1] - 0.1), np.abs(pts[:, 1] - 3.9)])
    assert np.median(edge) < 0.03
    drop = np.isnan(scan.ranges).mean()
    assert 0.01 < drop < 0.1
    # noise: relative error about 1 %
    truth = world.scan(scan.stamp + scan.time_offsets, scan.angles, scan.mount, 12.0)
    ok = np.isfinite(scan.ranges)
    rel = (scan.ranges[ok] - truth[ok]) / truth[ok]
    assert 0.007 < rel.std() < 0.013


def test_lidar_is_deterministic_for_a_seed():
    def one(seed):
        clock, world = _setup()
        lidar = SimLidar(SimLidar.Params(), DriverDeps(clock, rng=np.random.default_rng(seed), world=world))
        with lidar:
            _run(clock, world, 0.1)
            return lidar.latest_scan().ranges

    np.testing.assert_array_equal(one(3), one(3))
    assert not np.array_equal(one(3), one(4), equal_nan=True)


def test_imu_samples_at_rate_with_bias_and_distorted_magnetometer():
    clock, world = _setup(Pose2D(2.0, 2.0, 0.7))
    p = SimImu.Params()
    imu = SimImu(p, DriverDeps(clock, rng=np.random.default_rng(2), world=world))
    with imu:
        _run(clock, world, 1.0)
        samples = imu.read_samples()
    assert len(samples) == pytest.approx(100, abs=1)
    gyro = np.array([s.gyro for s in samples])
    acc = np.array([s.accel for s in samples])
    mag = np.array([s.mag for s in samples])
    np.testing.assert_allclose(gyro.mean(axis=0), p.gyro_bias_radps, atol=0.002)
    assert acc.mean(axis=0)[2] == pytest.approx(GRAVITY_MPS2 + p.accel_bias_mps2[2], abs=0.02)
    c, s = math.cos(0.7), math.sin(0.7)
    fx, fy, fz = p.mag_field_t
    body = np.array([c * fx + s * fy, -s * fx + c * fy, fz])
    expected = np.array(p.mag_soft_iron).reshape(3, 3) @ body + np.array(p.mag_hard_iron_t)
    np.testing.assert_allclose(mag.mean(axis=0), expected, atol=2e-7)
    assert np.linalg.norm(expected - body) > 1e-6  # the distortion is there


def test_imu_sees_the_robot_turn():
    clock, world = _setup()
    imu = SimImu(SimImu.Params(gyro_noise_radps=0.0), DriverDeps(clock, world=world))
    with imu:
        world.set_wheel_command([-5.0, 5.0, -5.0, 5.0])  # turn on the spot
        _run(clock, world, 1.0)
        last = imu.read_samples()[-1]
    wz = world.body_twist[2]
    assert wz > 0.5 and last.gyro[2] == pytest.approx(wz + SimImu.Params().gyro_bias_radps[2], abs=0.01)


def _moving(params=None):
    """A world whose robot drives and turns (so motion skews scans and shows on the IMU)."""
    grid = Canvas(6.0, 4.0, 0.05).border(0.1).grid()
    world = World(grid, SPEC, Pose2D(2.0, 2.0, 0.3), params=params or SimParams(wheel_slip_std=0.0),
                  rng=np.random.default_rng(0))
    world.set_wheel_command([4.0, 9.0, 4.0, 9.0])
    return SimClock(), world


def test_lidar_measures_beside_the_loop_and_publishes_each_revolution_when_complete():
    clock, world = _moving()
    p = SimLidar.Params(beams=360, range_noise_frac=0.0, dropout_prob=0.0)
    lidar = SimLidar(p, DriverDeps(clock, world=world))
    with lidar:
        _run(clock, world, 0.29)  # nobody asks for a scan: the driver measures anyway
        assert lidar.counters()["scans"] == 2
        _run(clock, world, 0.01)  # the third revolution completes at t = 0.3
        assert lidar.counters()["scans"] == 3
        scan = lidar.latest_scan()
        assert lidar.latest_scan() is scan  # the getter only picks up what is there
        assert lidar.health().ok
    assert scan.stamp == pytest.approx(0.2)
    # every beam was cast from the true pose at its own time, as the steps passed
    times = scan.stamp + scan.time_offsets
    truth = world.scan(times, scan.angles, scan.mount, p.range_max_m)
    np.testing.assert_allclose(scan.ranges, truth, rtol=0, atol=1e-9)
    unskewed = world.scan(np.full(len(scan), scan.stamp), scan.angles, scan.mount, p.range_max_m)
    assert np.nanmax(np.abs(scan.ranges - unskewed)) > 0.05  # the robot moved during the scan


def test_imu_publishes_each_sample_at_its_time_from_the_physics_steps():
    clock, world = _moving(SimParams(wheel_slip_std=0.0, physics_rate_hz=300.0))
    p = SimImu.Params(rate_hz=70.0, gyro_noise_radps=0.0, accel_noise_mps2=0.0, mag_noise_t=0.0)
    imu = SimImu(p, DriverDeps(clock, world=world))
    with imu:
        _run(clock, world, 0.5)
        assert imu.counters()["samples"] == 36  # k = 0 .. 35 at 70 Hz, nobody reading
        samples = imu.read_samples()
        assert imu.read_samples() == []
    stamps = np.array([s.stamp for s in samples])
    np.testing.assert_allclose(stamps, np.arange(36) / 70.0, atol=1e-12)
    # between physics steps, the truth is interpolated like the world's own history
    m = world.motion_at(stamps)  # vx, vy, wz, ax, ay, yaw
    assert np.ptp(m[:, 2]) > 0.5 and np.ptp(m[:, 3]) > 0.5  # it turned and accelerated
    gyro = np.array([s.gyro for s in samples])
    acc = np.array([s.accel for s in samples])
    mag = np.array([s.mag for s in samples])
    np.testing.assert_allclose(gyro[:, 2], m[:, 2] + p.gyro_bias_radps[2], atol=1e-12)
    np.testing.assert_allclose(acc[:, :2], m[:, 3:5] + np.array(p.accel_bias_mps2[:2]), atol=1e-9)
    fx, fy, fz = p.mag_field_t
    c, s = np.cos(m[:, 5]), np.sin(m[:, 5])
    body = np.stack([c * fx + s * fy, -s * fx + c * fy, np.full(len(c), fz)], axis=-1)
    expected = body @ np.array(p.mag_soft_iron).reshape(3, 3).T + np.array(p.mag_hard_iron_t)
    np.testing.assert_allclose(mag, expected, atol=1e-15)


def test_imu_noise_is_deterministic_for_a_seed():
    def one(seed):
        clock, world = _moving()
        imu = SimImu(SimImu.Params(), DriverDeps(clock, rng=np.random.default_rng(seed), world=world))
        with imu:
            _run(clock, world, 3.0)  # more samples than one noise block
            return np.array([np.concatenate([s.gyro, s.accel, s.mag]) for s in imu.read_samples()])

    a = one(1)
    assert a.shape == (256, 9)  # the queue keeps the newest 256
    np.testing.assert_array_equal(a, one(1))
    assert not np.array_equal(a, one(2))
