"""Hostile device values: readings that would overflow or are not finite are counted and dropped
where they enter (drivers/base.py); the loop never sees a traceback."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.base import DriverDeps, Imu, Lidar, MotorController
from drivers.motors.sim import SimMotors
from robotnav.core.clock import SimClock
from robotnav.core.types import ImuSample, LaserScan, Pose2D
from robotnav.maps.generate import Canvas
from robotnav.sim.params import SimParams
from robotnav.sim.world import RobotSpec, World


class Motors(MotorController):
    def _send_command(self, wheel_speeds_radps):
        pass

    def _send_stop(self):
        pass


GOOD = ([1, 2, 3, 4], [0.1, 0.2, 0.3, 0.4])


@pytest.mark.parametrize("counts, speeds", [
    ([10**30, 0, 0, 0], GOOD[1]),              # past int64: WheelState would raise OverflowError
    ([-(2**63), 0, 0, 0], GOOD[1]),
    ([1.5, 0, 0, 0], GOOD[1]),                 # not a whole count
    ([math.inf, 0, 0, 0], GOOD[1]),
    ([math.nan, 0, 0, 0], GOOD[1]),
    (GOOD[0], [math.nan, 0.0, 0.0, 0.0]),
    (GOOD[0], [1e300, 0.0, 0.0, 0.0]),         # finite, but no wheel turns at 1e300 rad/s
    ([1, 2, 3], GOOD[1]),                      # three wheels
])
def test_bad_wheel_readings_are_counted_and_dropped(counts, speeds):
    m = Motors(SimClock(), max_wheel_speed_radps=30.0)
    assert m._publish_wheels(1.0, *GOOD)
    assert not m._publish_wheels(2.0, counts, speeds)
    assert m.counters()["bad_states"] == 1
    state = m.latest_state()
    assert state.stamp == 1.0 and list(state.encoder_counts) == GOOD[0]


@pytest.mark.parametrize("stamp", [math.nan, math.inf, -math.inf])
def test_a_non_finite_wheel_stamp_is_dropped(stamp):
    m = Motors(SimClock(), max_wheel_speed_radps=30.0)
    assert not m._publish_wheels(stamp, *GOOD)
    assert m.counters()["bad_states"] == 1 and m.latest_state() is None


def test_the_simulator_with_10e30_counts_per_rev_drops_every_report_instead_of_raising():
    """The config refuses such a value; a world built past the config must still not crash."""
    clock = SimClock()
    grid = Canvas(6.0, 4.0, 0.05).border(0.1).grid()
    spec = RobotSpec(0.18, "mecanum", 0.0485, 0.095, 0.105, 30.0, 10**30)
    world = World(grid, spec, Pose2D(2.0, 2.0, 0.0), params=SimParams(wheel_slip_std=0.0),
                  rng=np.random.default_rng(0))
    m = SimMotors(SimMotors.Params(), DriverDeps(clock=clock, world=world))
    with m:
        for _ in range(50):
            m.command([5.0] * 4)
            clock.sleep_until(world.t + world.dt_s)
            world.step()
        assert m.counters()["bad_states"] > 0
        assert not m.health().ok  # no good state: stale, so the safety layer stops the robot


@pytest.mark.parametrize("accel, gyro, mag, counter", [
    ([1e300, 0.0, 9.8], [0.0, 0.0, 0.0], None, "bad_samples"),
    ([0.0, 0.0, 9.8], [0.0, 0.0, math.inf], None, "bad_samples"),
    ([0.0, 0.0, 9.8], [0.0, 0.0, 0.0], [1e10, 0.0, 0.0], "bad_mag"),
])
def test_implausible_imu_samples_are_counted(accel, gyro, mag, counter):
    imu = Imu(SimClock())
    imu._publish_sample(ImuSample(stamp=0.0, accel=accel, gyro=gyro, mag=mag))
    assert imu.counters()[counter] == 1
    if counter == "bad_mag":  # the sample is kept without its magnetometer
        assert imu.latest_sample().mag is None
    else:
        assert imu.latest_sample() is None


def _scan(n=10, offsets=None, stamp=0.0):
    a = np.linspace(-math.pi, math.pi, n, endpoint=False)
    return LaserScan(stamp=stamp, angles=a, ranges=np.full(n, 1.0),
                     time_offsets=np.zeros(n) if offsets is None else offsets)


@pytest.mark.parametrize("scan", [
    _scan(offsets=np.full(10, math.nan)),
    _scan(offsets=np.full(10, 1e300)),
    _scan(stamp=math.inf),
    _scan(n=0),
    _scan(n=200_000),
])
def test_bad_scans_are_counted_and_dropped(scan):
    lidar = Lidar(SimClock())
    assert not lidar._publish_scan(scan)
    assert lidar.counters()["bad_scans"] == 1 and lidar.latest_scan() is None


def test_invalid_ranges_are_beams_not_a_bad_scan():
    scan = _scan()
    scan = LaserScan(stamp=0.0, angles=scan.angles, ranges=np.array([math.nan, math.inf, 0.0, 1e300, -1.0] * 2),
                     time_offsets=scan.time_offsets)
    lidar = Lidar(SimClock())
    assert lidar._publish_scan(scan) and lidar.latest_scan() is scan
