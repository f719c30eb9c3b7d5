"""The driver interfaces: validation, staleness and counting live in the base; registry by name."""

import math

import numpy as np
import pytest

from drivers.base import DriverDeps
from drivers.mock import MockLidar, MockMotors
from drivers.registry import Registry, registry
from robotnav.core.clock import SimClock
from robotnav.core.errors import ConfigError
from robotnav.core.types import LaserScan


def test_registry_imports_only_the_chosen_backend_and_lists_names():
    reg = registry("lidar")
    assert reg.load("mock") is MockLidar
    with pytest.raises(ConfigError) as ei:
        reg.load("nonesuch", source="x.yaml")
    assert "expected one of mock, rplidar, sim" in str(ei.value)


def test_registry_reports_unimportable_backend_no_fallback():
    reg = Registry("lidar", {"broken": "drivers.does_not_exist:Nope"})
    with pytest.raises(ConfigError, match="importable"):
        reg.load("broken")


def test_lidar_staleness_and_bad_scan_counting():
    clock = SimClock()
    lidar = MockLidar(MockLidar.Params(rate_hz=10), DriverDeps(clock, stale_after_s=0.5))
    assert not lidar.health().ok and lidar.health().status == "no data yet"
    with lidar:
        scan = lidar.latest_scan()
        assert scan is not None and len(scan) == 360
        assert lidar.health().ok
        lidar.feed(LaserScan(0.0, [np.nan], [1.0], [0.0]))
        lidar.latest_scan()
        assert lidar.counters()["bad_scans"] == 1
        # nothing new arrives (device silent): stale after the timeout
        lidar._next_t = math.inf
        clock.advance(0.6)
        h = lidar.health()
        assert h.stale and not h.ok and "stale" in h.status


def test_motor_command_validation_clipping_and_watchdog():
    clock = SimClock()
    m = MockMotors(MockMotors.Params(counts_per_rev=1000, watchdog_s=0.2),
                   DriverDeps(clock, max_wheel_speed_radps=10.0))
    with m:
        m.command([20.0, 10.0, -5.0, 0.0])  # over the limit: scaled together
        np.testing.assert_allclose(m.sent[-1][1], [10.0, 5.0, -2.5, 0.0])
        assert m.counters()["clipped_commands"] == 1
        m.command([math.nan, 0, 0, 0])  # garbage never reaches the motors as a command
        np.testing.assert_allclose(m.sent[-1][1], [0, 0, 0, 0])
        assert m.counters()["bad_commands"] == 1
        m.command([2 * math.pi, 0, 0, 0])
        clock.advance(0.1)
        s = m.latest_state()
        assert s.encoder_counts[0] == 100  # 0.1 rev
        clock.advance(1.0)  # no command: watchdog stops the wheel after 0.2 s
        s = m.latest_state()
        assert s.encoder_counts[0] == 200 and s.wheel_speeds_radps[0] == 0.0
