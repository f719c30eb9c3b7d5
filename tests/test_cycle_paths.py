"""The control cycle's cheaper paths decide what the plain numpy versions decided: the safety
layer's compiled stop-zone test, the path selector's reused projection, the motor command's
array path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.base import MotorController
from robotnav.config import LimitsConfig
from robotnav.control.safety import SafetyLayer
from robotnav.core.clock import SimClock
from robotnav.core.types import LaserScan, Path, Pose2D, Twist2D
from robotnav.navigation.local_goal import LocalGoalSelector

LIM = LimitsConfig(max_vx_mps=0.5, max_vy_mps=0.4, max_wz_radps=1.5, max_ax_mps2=1.0,
                   max_ay_mps2=1.0, max_alpha_radps2=3.0, max_wheel_speed_radps=30.0, min_vx_mps=-0.2)


def _stop_zone_numpy(s: SafetyLayer, twist: Twist2D, scan: LaserScan) -> bool:
    """The stop-zone test as the numpy code wrote it (scan.points_base(), then the zone)."""
    speed = math.hypot(twist.vx, twist.vy)
    if speed < 1e-3:
        return False
    pts = scan.points_base()
    px, py = pts[:, 0], pts[:, 1]
    zone = s.footprint_radius_m + s.stop_margin_m + speed * speed / (2 * max(s.limits.max_ax_mps2, 1e-6))
    near = np.hypot(px, py) < zone
    px, py = px[near], py[near]
    ux, uy = twist.vx / speed, twist.vy / speed
    lateral = np.abs(-px * uy + py * ux)
    return bool(np.any(((px * ux + py * uy) > 0) & (lateral < s.footprint_radius_m + s.stop_margin_m)))


def test_the_compiled_stop_zone_stops_exactly_when_the_numpy_test_does():
    rng = np.random.default_rng(14)
    s = SafetyLayer(LIM, 0.18, 0.05, control_period_s=0.05)
    outcomes = set()
    for i in range(400):
        n = int(rng.integers(1, 400))
        angles = np.sort(rng.uniform(-math.pi, math.pi, n))
        ranges = rng.uniform(0.0, 1.2, n)
        ranges[rng.random(n) < 0.1] = np.nan
        ranges[rng.random(n) < 0.05] = np.inf
        mount = Pose2D(rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(-math.pi, math.pi))
        scan = LaserScan(float(i), angles, ranges, np.zeros(n), range_min=0.15, range_max=1.0, mount=mount)
        a = rng.uniform(-math.pi, math.pi)
        v = rng.choice([0.0, 5e-4, 0.05, 0.3, 0.5])
        twist = Twist2D(v * math.cos(a), v * math.sin(a), rng.uniform(-1, 1))
        want = _stop_zone_numpy(s, twist, scan)
        assert s.obstacle_in_stop_zone(twist, scan) == want, i
        assert s.obstacle_in_stop_zone(twist, scan) == want, i  # the same scan again: its beams' trig kept
        outcomes.add(want)
    assert outcomes == {True, False}


def _loop_path() -> Path:
    """Out along y = 0, round and back along y = 0.3: points near the start are near the end."""
    t = np.linspace(0.0, 1.0, 60)
    out = np.stack([4.0 * t, np.zeros_like(t)], 1)
    turn = np.stack([4.0 + 0.15 * np.sin(np.pi * t), 0.15 - 0.15 * np.cos(np.pi * t)], 1)[1:]
    back = np.stack([4.0 - 4.0 * t, np.full_like(t, 0.3)], 1)[1:]
    pts = np.concatenate([out, turn, back])
    return Path(pts, key_points=pts[[0, 59, 118, -1]])


def test_the_selector_reuses_a_projection_only_for_the_same_pose():
    rng = np.random.default_rng(3)
    cached = LocalGoalSelector(_loop_path(), np.inf, 0.35, 0.5, blend_m=0.8)
    fresh = LocalGoalSelector(_loop_path(), np.inf, 0.35, 0.5, blend_m=0.8)
    xs = np.concatenate([np.linspace(0.0, 4.1, 40), np.linspace(4.1, 0.0, 40)])
    ys = np.concatenate([np.zeros(40), np.full(40, 0.3)]) + rng.normal(0.0, 0.05, 80)
    for x, y in zip(xs, ys, strict=True):
        for xy in ((x, y), (x + 0.01, y), (x, y)):
            fresh._last_projection = None
            assert cached.distance_from_path(xy) == fresh.distance_from_path(xy)
            fresh._last_projection = None
            assert cached.remaining_m(xy) == fresh.remaining_m(xy)
        fresh._last_projection = None
        np.testing.assert_array_equal(cached.update(np.array([x, y])), fresh.update(np.array([x, y])))
        assert cached.progress_m() == fresh.progress_m()
    assert cached.progress_m() > 8.0  # went round: the lower bound of the projection moved on


class _Recording(MotorController):
    def __init__(self) -> None:
        super().__init__(SimClock(), max_wheel_speed_radps=10.0)
        self.sent: list = []

    def _send_command(self, wheel_speeds_radps: np.ndarray) -> None:
        self.sent.append(wheel_speeds_radps)

    def _send_stop(self) -> None:
        self.sent.append("stop")


@pytest.mark.parametrize("speeds", [[1.0, -2.0, 3.0, -4.0], [20.0, 10.0, -5.0, 0.0], [-30.0, 0.0, 0.0, 15.0],
                                    [math.nan, 0.0, 0.0, 0.0], [0.0, math.inf, 0.0, 0.0], [1.0, 2.0, 3.0],
                                    [0.0, 0.0, 0.0, 0.0, 0.0]])
def test_a_motor_command_as_an_array_is_sent_as_the_same_command_as_a_list(speeds):
    by_list, by_array = _Recording(), _Recording()
    by_list.command(list(speeds))
    arr = np.array(speeds)
    by_array.command(arr)
    a, b = by_list.sent[-1], by_array.sent[-1]
    if isinstance(a, str):
        assert b == a == "stop"
    else:
        assert a.dtype == b.dtype and a.tolist() == b.tolist()
        arr[:] = 99.0  # the caller's array is its own: what was sent does not change with it
        assert b.tolist() == a.tolist()
    assert by_list.counters() == by_array.counters()


def test_obstacle_rows_with_a_negative_radius_are_dropped_even_when_every_value_is_finite():
    from robotnav.control.dwa import _clean_obstacles

    rows = [(1.0, 0.5, -0.3, 0.0, 0.2), (1.0, 5.0, 0.0, 0.0, -1.0), (2.0, -1.0, 0.0, 0.4, 0.0)]
    stats: dict = {}
    got = _clean_obstacles(rows, stats)
    assert stats["dropped_obstacles"] == 1 and got.tolist() == [list(rows[0]), list(rows[2])]
    stats = {}
    assert _clean_obstacles(rows[:1] + rows[2:], stats).tolist() == got.tolist() and stats["dropped_obstacles"] == 0
    stats = {}
    assert _clean_obstacles(np.array(rows), stats).tolist() == got.tolist() and stats["dropped_obstacles"] == 1
