import math

import numpy as np
import pytest

from robotnav.config import LimitsConfig
from robotnav.control.safety import SafetyLayer
from robotnav.core.types import LaserScan, Twist2D

LIM = LimitsConfig(max_vx_mps=0.5, max_vy_mps=0.4, max_wz_radps=1.5, max_ax_mps2=1.0,
                   max_ay_mps2=1.0, max_alpha_radps2=3.0, max_wheel_speed_radps=30.0, min_vx_mps=-0.2)


def scan_with_point_at(x, y, n=360):
    a = np.linspace(-math.pi, math.pi, n, endpoint=False)
    r = np.full(n, np.inf)
    i = int(np.argmin(np.abs(np.angle(np.exp(1j * (a - math.atan2(y, x)))))))
    r[i] = math.hypot(x, y)
    return LaserScan(0.0, a, r, np.zeros(n))


def test_clamps_velocity_and_acceleration():
    s = SafetyLayer(LIM, 0.18, 0.05, control_period_s=0.05)
    out = [s.filter(Twist2D(2.0, -2.0, 5.0), scan=None).twist for _ in range(30)]
    assert (out[0].vx, out[0].vy, out[0].wz) == pytest.approx((0.05, -0.05, 0.15))  # a * dt per cycle
    for a, b in zip(out, out[1:], strict=False):
        assert abs(b.vx - a.vx) <= 0.05 + 1e-12 and abs(b.wz - a.wz) <= 0.15 + 1e-12
    assert out[-1].vx == 0.5 and out[-1].vy == -0.4 and out[-1].wz == 1.5


def test_obstacle_ahead_stops_in_same_cycle_but_not_behind_or_when_rotating():
    s = SafetyLayer(LIM, 0.18, 0.05, control_period_s=0.05)
    for _ in range(20):
        s.filter(Twist2D(0.3, 0, 0), scan=None)
    # zone at 0.3 m/s: 0.18 + 0.05 + 0.3^2 / (2 * 1.0) = 0.275 m
    assert not s.filter(Twist2D(0.3, 0, 0), scan=scan_with_point_at(0.30, 0.0)).stopped
    d = s.filter(Twist2D(0.3, 0, 0), scan=scan_with_point_at(0.27, 0.0))
    assert d.stopped and d.twist.is_zero() and d.cause == "obstacle in stop zone"
    assert s.stop_counts() == {"obstacle in stop zone": 1}
    # the same obstacle behind the robot does not stop forward motion
    s2 = SafetyLayer(LIM, 0.18, 0.05, control_period_s=0.05)
    assert not s2.filter(Twist2D(0.05, 0, 0), scan=scan_with_point_at(-0.25, 0.0)).stopped
    # rotating in place is always allowed (circular footprint)
    assert not s2.filter(Twist2D(0, 0, 0.1), scan=scan_with_point_at(0.2, 0.0)).stopped
    # strafing towards an obstacle on the left stops
    s3 = SafetyLayer(LIM, 0.18, 0.05, control_period_s=0.05)
    assert s3.filter(Twist2D(0, 0.05, 0), scan=scan_with_point_at(0.0, 0.22)).stopped


def test_stale_inputs_stop_and_are_counted_by_cause():
    s = SafetyLayer(LIM, 0.18, 0.05, control_period_s=0.05)
    d = s.filter(Twist2D(0.3, 0, 0), scan=None, inputs_fault="lidar stale: no scan for 0.6 s")
    assert d.stopped and d.twist.is_zero()
    s.filter(Twist2D(0.3, 0, 0), scan=None, inputs_fault="lidar stale: no scan for 0.7 s")
    assert s.stop_counts() == {"lidar stale": 1}  # one episode, however its details change
    d = s.filter(Twist2D(0.3, 0, 0), scan=None)
    assert not d.stopped and d.twist.vx == 0.05  # resumes, ramping from zero
    assert not s.filter(Twist2D(math.nan, 0, 0), scan=None).twist.vx


def test_stop_zone_follows_each_new_scan_and_its_beam_angles():
    s = SafetyLayer(LIM, 0.18, 0.05, control_period_s=0.05)
    ahead, clear = scan_with_point_at(0.22, 0.0), scan_with_point_at(3.0, 0.0)
    go = Twist2D(0.3, 0.0, 0.0)
    assert s.obstacle_in_stop_zone(go, ahead) and s.obstacle_in_stop_zone(go, ahead)  # same scan twice
    assert not s.obstacle_in_stop_zone(go, clear)
    # the same ranges with the beams turned by 180 degrees: the point is now behind the robot
    turned = LaserScan(1.0, np.angle(np.exp(1j * (ahead.angles + math.pi))), ahead.ranges, np.zeros(len(ahead)))
    assert not s.obstacle_in_stop_zone(go, turned)
    assert s.obstacle_in_stop_zone(Twist2D(-0.15, 0.0, 0.0), turned)
