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


# -- each compiled piece against its numpy reference, exactly -------------------------------------

def _assert_results_equal(a, b):
    """Two DWAResults: the same command and, bit for bit, the same candidates, terms and scores."""
    assert (a.best_index, a.reason, a.ok, a.twist) == (b.best_index, b.reason, b.ok, b.twist)
    assert a.stats == b.stats
    np.testing.assert_array_equal(a.candidates, b.candidates)
    np.testing.assert_array_equal(a.admissible, b.admissible)
    for name, x in a.terms.as_dict().items():
        np.testing.assert_array_equal(x, getattr(b.terms, name), err_msg=name)
    for name in ("head", "stob", "dyob", "velo", "total"):
        np.testing.assert_array_equal(getattr(a.scores, name), getattr(b.scores, name), err_msg=name)


@pytest.mark.parametrize("variant", ["mecanum", "smooth", "differential", "scan_only", "speed_limit"])
def test_fused_cycle_equals_the_numpy_reference_bit_for_bit(variant):
    from robotnav.control.kinematics import DifferentialKinematics

    rng = np.random.default_rng(7 + len(variant))
    params = DWAParams(epsilon_smooth=0.3 if variant == "smooth" else 0.0)
    kin = DifferentialKinematics(0.0485, 0.105) if variant == "differential" else KIN
    fused = DWAController(params, LIMITS, kin, 0.18, 0.05, fused=True)
    ref = DWAController(params, LIMITS, kin, 0.18, 0.05, fused=False)
    for _ in range(25):
        grid, pose, vel, goal, scan, obstacles = _scene(rng)
        if variant == "differential":
            vel = Twist2D(vel.vx, 0.0, vel.wz)
        kw = dict(static_field=None if variant == "scan_only" else grid.distance, scan_points_xy=scan,
                  dynamic_obstacles=obstacles, speed_limit_mps=0.15 if variant == "speed_limit" else None)
        _assert_results_equal(fused.compute(pose, vel, goal, **kw), ref.compute(pose, vel, goal, **kw))


def test_edt_kernel_equals_scipy():
    from scipy import ndimage

    from robotnav.control import fused as F

    rng = np.random.default_rng(3)
    for _ in range(200):
        shape = tuple(int(n) for n in rng.integers(1, 60, 2))
        occ = rng.random(shape) < rng.choice([0.002, 0.02, 0.2, 0.7])
        if not occ.any():
            occ[tuple(rng.integers(0, s) for s in shape)] = True
        np.testing.assert_array_equal(F.edt(occ), ndimage.distance_transform_edt(~occ))


def test_pairwise_sum_is_numpys_sum():
    from robotnav.control import fused as F

    rng = np.random.default_rng(4)
    for n in [*range(0, 300), 567, 1023, 1025, 2145, 50_000]:
        a = rng.normal(size=n) * rng.choice([1e-3, 1.0, 1e5])
        a[rng.random(n) < 0.3] = 0.0  # as the normalised terms: zero where not admissible
        assert F.pairwise_sum(a) == a.sum(), n


def test_wrap_kernel_is_wrap_angle():
    from robotnav.control import fused as F
    from robotnav.core.types import wrap_angle

    rng = np.random.default_rng(5)
    a = np.concatenate([rng.uniform(-20, 20, 5000), [0.0, math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 2 * math.pi]])
    np.testing.assert_array_equal([F.wrap(x) for x in a], wrap_angle(a))


def test_window_kernels_equal_build_window():
    from robotnav.control import fused as F
    from robotnav.control.clearance import build_window

    rng = np.random.default_rng(6)
    for i in range(60):
        grid, pose, _, _, scan, _ = _scene(rng)
        field = None if i % 4 == 0 else grid.distance
        pts = scan if i % 5 else scan[:0]
        if i % 7 == 0:
            pts = pts + 50.0  # all of them outside the window
        half = rng.uniform(0.3, 1.5)
        bounds = np.array([pose.x - half, pose.y - rng.uniform(0.3, 1.5), pose.x + half, pose.y + 0.8])
        ref = build_window(bounds, field, pts if len(pts) else None, 0.05)
        geom = (0.05, 0.0, 0.0) if field is None else (field.resolution, field.origin.x, field.origin.y)
        values, x0, y0, ok = F.window_values(np.zeros((1, 1)) if field is None else field.values,
                                             field is not None, *geom, np.ascontiguousarray(pts), bounds)
        assert ok == (ref is not None)
        if ref is None:
            continue
        assert (x0, y0) == (ref.x0, ref.y0)
        np.testing.assert_array_equal(values, ref.values)
        np.testing.assert_array_equal(F.coefficients(values), np.stack(ref._coeffs, axis=-1))


@pytest.mark.parametrize("holonomic", [True, False])
def test_prepare_kernel_samples_the_window_of_candidates(holonomic):
    from robotnav.control import fused as F
    from robotnav.control.kinematics import DifferentialKinematics

    rng = np.random.default_rng(8)
    kin = KIN if holonomic else DifferentialKinematics(0.0485, 0.105)
    ctl = DWAController(DWAParams(), LIMITS, kin, 0.18, 0.05)
    for _ in range(100):
        vel = Twist2D(rng.uniform(-0.4, 0.7), rng.uniform(-0.6, 0.6) if holonomic else 0.0, rng.uniform(-2, 2))
        limit = rng.choice([None, 0.05, 0.3])
        allowed = math.inf if limit is None else max(limit, math.hypot(vel.vx, vel.vy) - 0.05, 0.0)
        v, speed, *_ = F.prepare(np.array([vel.vx, vel.vy, vel.wz]), allowed, np.array([1.0, 0.0]), ctl._kin,
                                 holonomic, ctl._constants, ctl._times32, ctl._stob_times32)
        ref = ctl.candidates(vel, limit)
        np.testing.assert_array_equal(v, ref)
        np.testing.assert_array_equal(speed, np.hypot(ref[:, 0], ref[:, 1]))
