"""The compiled DWA kernels choose what the numpy reference chooses, on randomised scenes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotnav.config import LimitsConfig
from robotnav.control.dwa import DWAController
from robotnav.control.kinematics import MecanumKinematics
from robotnav.control.params import DWAParams
from robotnav.core.types import Pose2D, Twist2D
from robotnav.maps.grid import OccupancyGrid

LIMITS = LimitsConfig(max_vx_mps=0.5, max_vy_mps=0.4, max_wz_radps=1.5, max_ax_mps2=1.0,
                      max_ay_mps2=1.0, max_alpha_radps2=3.0, max_wheel_speed_radps=30.0, min_vx_mps=-0.2)
KIN = MecanumKinematics(0.0485, 0.095, 0.105)


def _scene(rng):
    occ = np.zeros((80, 100), bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    for _ in range(rng.integers(2, 7)):  # random boxes
        x, y = rng.integers(5, 90), rng.integers(5, 70)
        occ[y:y + rng.integers(2, 10), x:x + rng.integers(2, 10)] = True
    grid = OccupancyGrid(occ, 0.05)
    free = np.argwhere(grid.distance.values > 0.3)
    iy, ix = free[rng.integers(len(free))]
    pose = Pose2D((ix + 0.5) * 0.05, (iy + 0.5) * 0.05, rng.uniform(-math.pi, math.pi))
    vel = Twist2D(rng.uniform(-0.2, 0.5), rng.uniform(-0.4, 0.4), rng.uniform(-1.5, 1.5))
    goal = (pose.x + rng.uniform(-2, 2), pose.y + rng.uniform(-2, 2))
    n = rng.integers(0, 300)
    ang = rng.uniform(-math.pi, math.pi, n)
    r = rng.uniform(0.25, 2.0, n)
    scan = np.stack([pose.x + r * np.cos(ang), pose.y + r * np.sin(ang)], axis=-1)
    m = rng.integers(0, 5)
    a, d = rng.uniform(-math.pi, math.pi, m), rng.uniform(0.5, 2.5, m)
    obstacles = np.stack([pose.x + d * np.cos(a), pose.y + d * np.sin(a), rng.uniform(-1, 1, m),
                          rng.uniform(-1, 1, m), rng.uniform(0.1, 0.3, m)], axis=-1)
    return grid, pose, vel, goal, scan, obstacles


@pytest.mark.parametrize("yaw_mode", ["hold", "face_goal"])
def test_fused_kernels_pick_the_numpy_references_command(yaw_mode):
    rng = np.random.default_rng(20261216)
    params = DWAParams(yaw_mode=yaw_mode)
    fused = DWAController(params, LIMITS, KIN, 0.18, 0.05, fused=True)
    ref = DWAController(params, LIMITS, KIN, 0.18, 0.05, fused=False)
    kinds = set()
    for _ in range(60):
        grid, pose, vel, goal, scan, obstacles = _scene(rng)
        kw = dict(static_field=grid.distance, scan_points_xy=scan, dynamic_obstacles=obstacles)
        a, b = fused.compute(pose, vel, goal, **kw), ref.compute(pose, vel, goal, **kw)
        kinds.add(b.reason)
        assert a.best_index == b.best_index and a.reason == b.reason
        assert a.twist == b.twist
        np.testing.assert_array_equal(a.admissible, b.admissible)
        np.testing.assert_allclose(a.terms.clearance_m, b.terms.clearance_m, rtol=0, atol=1e-6)
        np.testing.assert_allclose(a.terms.dyob_m, b.terms.dyob_m, rtol=0, atol=1e-6)
        np.testing.assert_allclose(a.terms.free_dist_m, b.terms.free_dist_m, rtol=0, atol=1e-6)
        np.testing.assert_allclose(a.scores.total, b.scores.total, rtol=1e-5, atol=1e-7)  # float32 ulps
    assert len(kinds) >= 2, kinds  # the scenes exercise more than one outcome
