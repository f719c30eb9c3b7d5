"""Scan matching against the static map, and the whole localiser on synthetic patrols."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from robotnav.control.kinematics import MecanumKinematics
from robotnav.core.types import Pose2D
from robotnav.localization import LocalizationParams, Localizer, ScanMatcher
from robotnav.localization.localizer import deskew
from robotnav.maps.grid import OccupancyGrid
from robotnav.maps.io import load_map
from robotnav.sim.scene import Scene, box, pacer, post
from robotnav.sim.streams import SensorSpec, SyntheticRun, run_localizer
from robotnav.sim.trajectories import EllipsePatrol, Still, TwistProfile

KIN = MecanumKinematics(0.0485, 0.095, 0.105)
CPR = 1320
SM = LocalizationParams().scan_match


@pytest.fixture(scope="module")
def lab(request) -> OccupancyGrid:
    import pathlib
    return load_map(pathlib.Path(__file__).resolve().parents[1] / "config" / "maps" / "lab.yaml")


def _scan_points(scene: Scene, pose, spec=None, seed=0):
    spec = SensorSpec() if spec is None else spec
    run = SyntheticRun(scene, Still(pose), KIN, spec, duration_s=0.2, seed=seed)
    return run.scan(0.0).points_base()


def _err(a: Pose2D, b: Pose2D):
    return a.distance_to(b), abs(math.remainder(a.yaw - b.yaw, 2 * math.pi))


# the matcher ------------------------------------------------------------------------------------
@pytest.mark.parametrize("noisy", [False, True])
@pytest.mark.parametrize("truth,offset", [
    (Pose2D(2.0, 2.0, 0.4), (0.10, -0.08, 0.05)),
    (Pose2D(6.5, 4.5, -2.0), (-0.05, 0.12, -0.08)),
    (Pose2D(1.5, 8.0, 1.2), (0.08, 0.08, 0.0)),
])
def test_scan_matching_recovers_a_known_offset_on_the_bundled_map(lab, truth, offset, noisy):
    spec = SensorSpec() if noisy else SensorSpec().noiseless()
    pts = _scan_points(Scene(lab), truth, spec, seed=1)
    prior = Pose2D(truth.x + offset[0], truth.y + offset[1], truth.yaw + offset[2])
    res = ScanMatcher(lab, SM).match(pts, prior, prior_std_m=0.05, prior_std_rad=0.05)
    assert res.ok, res.reason
    d, dyaw = _err(res.pose, truth)
    assert d < (0.01 if noisy else 0.003) and dyaw < (0.005 if noisy else 0.002)
    # the reported covariance covers the actual error
    e = np.array([res.pose.x - truth.x, res.pose.y - truth.y, dyaw])
    assert e @ np.linalg.solve(res.cov, e) < 16.27
    assert np.linalg.eigvalsh(res.cov)[0] > 0


def test_moving_people_and_unmapped_boxes_are_down_weighted(lab):
    truth = Pose2D(3.0, 2.5, 0.3)
    clutter = [box(3.8, 2.4, 0.4, 0.4), box(2.15, 1.3, 0.3, 0.6), box(3.7, 3.7, 0.4, 0.6)]
    people = [post(2.2, 3.2, 0.25), post(3.9, 1.7, 0.25)]  # standing still
    pts = _scan_points(Scene(lab, clutter, people), truth, SensorSpec(), seed=2)
    prior = Pose2D(truth.x - 0.06, truth.y + 0.05, truth.yaw + 0.04)
    res = ScanMatcher(lab, SM).match(pts, prior, 0.05, 0.05)
    assert res.ok and res.inlier_fraction < 0.95  # the clutter is there...
    d, dyaw = _err(res.pose, truth)
    assert d < 0.015 and dyaw < 0.006  # ...and does not pull the pose


def test_a_corridor_is_degenerate_and_rejected():
    occ = np.zeros((40, 800), dtype=bool)  # 40 m x 2 m corridor, no ends within lidar range
    occ[:2] = occ[-2:] = True
    occ[:, :2] = occ[:, -2:] = True
    corridor = OccupancyGrid(occ, 0.05)
    truth = Pose2D(20.0, 1.0, 0.0)
    pts = _scan_points(Scene(corridor), truth, SensorSpec(range_max_m=8.0), seed=3)
    res = ScanMatcher(corridor, SM).match(pts, Pose2D(20.05, 1.0, 0.0), 0.03, 0.02)
    assert not res.ok and res.reason == "degenerate"


def test_a_scan_of_somewhere_else_is_rejected(lab):
    rng = np.random.default_rng(4)
    a = rng.uniform(-math.pi, math.pi, 700)
    r = rng.uniform(0.3, 1.2, 700)  # clutter all around, nothing like the map
    res = ScanMatcher(lab, SM).match(np.stack([r * np.cos(a), r * np.sin(a)], -1), Pose2D(4.0, 4.0, 0.0),
                                     0.05, 0.05)
    assert not res.ok and res.reason in ("few_inliers", "high_residual")


def test_deskewing_a_scan_taken_while_turning_and_driving(lab):
    traj = TwistProfile(Pose2D(2.0, 2.0, 0.0), (0.5, 0.0, 1.5), ramp_s=0.001, cruise_s=10.0)
    run = SyntheticRun(Scene(lab), traj, KIN, SensorSpec().noiseless(), duration_s=2.0)
    scan = run.scan(1.0)
    offs = scan.time_offsets
    ref = 0.5 * (offs.min() + offs.max())
    truth = run.truth(1.0 + ref)
    m = scan.valid_mask()
    pts = scan.points_base(m)
    matcher = ScanMatcher(lab, SM)
    prior = Pose2D(truth.x + 0.03, truth.y - 0.03, truth.yaw + 0.02)
    straight = deskew(pts, offs[m] - ref, 0.5, 0.0, 1.5)
    good = matcher.match(straight, prior, 0.05, 0.05)
    raw = matcher.match(pts, prior, 0.05, 0.05)
    assert good.ok
    d, dyaw = _err(good.pose, truth)
    assert d < 0.005 and dyaw < 0.003
    assert not raw.ok or _err(raw.pose, truth)[0] > 3 * d or raw.rms_m > 2 * good.rms_m


# the whole localiser ---------------------------------------------------------------------------
@pytest.mark.parametrize("direction", [0.0, 2.0, 4.0])
def test_converges_from_a_wrong_initial_pose(lab, direction):
    traj = EllipsePatrol()
    run = SyntheticRun(Scene(lab), traj, KIN, SensorSpec(), duration_s=4.0, seed=6)
    s = traj.start
    sign = 1 if direction < 3 else -1
    wrong = Pose2D(s.x + 0.3 * math.cos(direction), s.y + 0.3 * math.sin(direction),
                   s.yaw + sign * math.radians(10))
    loc = Localizer(LocalizationParams(), KIN, lab, wrong, 0.0, CPR)
    out = run_localizer(run, loc)
    errs = [e.pose.distance_to(t) for e, t in zip(out["estimates"], out["truths"], strict=True)]
    assert errs[0] > 0.25
    assert max(errs[20:]) < 0.02  # within 2 cm after a second, and it stays there
    assert out["estimates"][-1].healthy
    assert out["figures"]["loc_final_error_m"] < 0.01


@pytest.mark.parametrize("direction", [0.0, 4.2])
def test_a_rough_initial_pose_with_a_large_uncertainty_is_found_by_the_coarse_search(lab, direction):
    traj = EllipsePatrol()
    run = SyntheticRun(Scene(lab), traj, KIN, SensorSpec(), duration_s=2.0, seed=6)
    s = traj.start
    wrong = Pose2D(s.x + 0.45 * math.cos(direction), s.y + 0.45 * math.sin(direction),
                   s.yaw - math.radians(15))  # Gauss-Newton alone falls into a wrong minimum here
    p = dataclasses.replace(LocalizationParams(), initial_std_m=0.3, initial_std_rad=0.2,
                            max_position_std_m=0.5, max_yaw_std_rad=0.5)
    loc = Localizer(p, KIN, lab, wrong, 0.0, CPR)
    out = run_localizer(run, loc)
    assert out["stats"]["scan_match_searches"] >= 1
    assert out["figures"]["loc_final_error_m"] < 0.01


def test_a_confident_but_wrong_filter_is_relocalised_by_consistent_matches(lab):
    traj = EllipsePatrol()
    run = SyntheticRun(Scene(lab), traj, KIN, SensorSpec(), duration_s=4.0, seed=7)
    s = traj.start
    p = dataclasses.replace(LocalizationParams(), initial_std_m=0.01, initial_std_rad=0.005)
    loc = Localizer(p, KIN, lab, Pose2D(s.x + 0.15, s.y - 0.1, s.yaw), 0.0, CPR)
    out = run_localizer(run, loc)
    st = out["stats"]
    assert st["gated_by_kind"].get("scan", 0) >= SM.relocalize_after
    assert st["scan_relocalized"] >= 1
    assert out["figures"]["loc_final_error_m"] < 0.01


def _patrol(lab, scan_matching: bool, duration=30.0):
    scene = Scene(lab, [box(7.7, 1.2, 0.4, 0.4), box(0.3, 4.3, 0.4, 0.6)],  # unmapped boxes
                  [pacer((3.0, 1.5), (3.0, 4.5), 0.5)])  # a person walking up and down
    traj = EllipsePatrol()
    run = SyntheticRun(scene, traj, KIN, SensorSpec(), duration_s=duration, seed=8)
    loc = Localizer(LocalizationParams(scan_matching=scan_matching), KIN, lab, traj.start, 0.0, CPR)
    return run_localizer(run, loc)


def test_patrol_with_default_sensor_noise_meets_the_targets(lab):
    """Encoder quantisation, 2 % slip, gyro noise and bias, 1 % lidar noise, clutter, a person."""
    on = _patrol(lab, True)["figures"]
    assert on["loc_rmse_m"] <= 0.03
    assert on["loc_final_error_m"] <= 0.02
    assert on["loc_max_error_m"] < 0.05  # no divergence
    assert on["loc_yaw_rmse_rad"] < 0.01
    assert on["unhealthy_cycles"] == 0
    off = _patrol(lab, False)["figures"]  # odometry + IMU only, for comparison
    assert off["loc_rmse_m"] > 2 * on["loc_rmse_m"]
    assert off["loc_max_error_m"] < 0.5  # drifts, but boundedly over 30 s


@pytest.mark.parametrize("wz", [0.0, 3e-10, -0.7, 2.5])
def test_compiled_deskew_is_the_numpy_deskew(wz):
    from robotnav.localization import _kernels

    rng = np.random.default_rng(11)
    for _ in range(20):
        n = int(rng.integers(0, 900))
        pts = rng.uniform(-6.0, 6.0, (n, 2))
        dts = rng.uniform(-0.05, 0.05, n)
        vx, vy = rng.uniform(-0.5, 0.5, 2)
        np.testing.assert_array_equal(_kernels.deskew(pts, dts, vx, vy, wz), deskew(pts, dts, vx, vy, wz))


def test_smallest_eigenvalue_kernel_is_eigvalsh():
    from robotnav.localization import _kernels

    rng = np.random.default_rng(12)
    for i in range(2000):
        J = rng.normal(size=(int(rng.integers(1, 40)), 3)) * rng.choice([1e-3, 1.0, 1e3], 3)
        H = J.T @ J  # as J^T W J: positive semidefinite, from well to badly conditioned
        if i % 10 == 0:
            H = np.diag(rng.uniform(0.0, 100.0, 3))
        want = np.linalg.eigvalsh(H)[0]
        got = _kernels.smallest_eigenvalue(H)
        assert abs(got - want) <= 1e-13 * np.abs(H).max() + 1e-300, (H, got, want)


def test_the_compiled_base_points_are_the_scans_points_base_bit_for_bit():
    """The localiser's scan endpoints (one compiled pass) against LaserScan.points_base, through
    mounts turned and offset, with invalid beams dropped."""
    import math

    from robotnav.core.types import BeamTrig, LaserScan, Pose2D
    from robotnav.localization import _kernels

    rng = np.random.default_rng(4)
    trig = BeamTrig()
    for yaw in (0.0, math.pi, 0.3, -2.0):
        n = int(rng.integers(300, 720))
        ranges = rng.uniform(0.1, 8.0, n)
        ranges[rng.random(n) < 0.1] = np.nan
        scan = LaserScan(0.0, np.linspace(-math.pi, math.pi, n, endpoint=False), ranges, np.zeros(n),
                         mount=Pose2D(0.12, -0.03, yaw))
        m = scan.valid_mask()
        idx = np.flatnonzero(m)
        ca, sa = trig(scan.angles)
        got = _kernels.base_points(scan.ranges[idx], ca, sa, idx, 0.12, -0.03, math.cos(yaw), math.sin(yaw))
        assert np.array_equal(got, scan.points_base(m))
