"""The localisation filter: odometry, gyro, gating, out-of-order handling, garbage, health, config."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from robotnav.control.kinematics import MecanumKinematics
from robotnav.core.configschema import Context, load_section
from robotnav.core.errors import ConfigError
from robotnav.core.types import ImuSample, LaserScan, Pose2D, WheelState
from robotnav.localization import (
    LocalizationParams,
    Localizer,
    MagCalibration,
    WheelOdometry,
    localization_metrics,
)
from robotnav.localization.odometry import OdomReject, OdomTwist
from robotnav.maps.bundled import build_lab
from robotnav.sim.scene import Scene
from robotnav.sim.streams import SensorSpec, SyntheticRun, run_localizer
from robotnav.sim.trajectories import EllipsePatrol, TwistProfile

KIN = MecanumKinematics(0.0485, 0.095, 0.105)
CPR = 1320
LAB = build_lab()
LAB_SCENE = Scene(LAB)
COUNT_YAW_RAD = 0.0485 * 2 * math.pi / CPR / (0.095 + 0.105)  # yaw from one count on every wheel


def _ws(t, counts, speeds=(0, 0, 0, 0)):
    return WheelState(t, np.asarray(counts, dtype=np.int64), np.asarray(speeds, dtype=float))


def _imu(t, gz, mag=None):
    return ImuSample(t, np.array([0.0, 0.0, 9.81]), np.array([0.0, 0.0, gz]), mag)


def _params(**kw) -> LocalizationParams:
    return dataclasses.replace(LocalizationParams(scan_matching=False), **kw)


def _noiseless_run(twist, duration=5.0):
    start = Pose2D(2.0, 2.0, 0.3)
    traj = TwistProfile(start, twist, ramp_s=1.0, cruise_s=2.0)
    spec = dataclasses.replace(SensorSpec().noiseless(), scan_rate_hz=1.0)
    return SyntheticRun(LAB_SCENE, traj, KIN, spec, duration_s=duration), start


# odometry ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("twist", [(0.4, 0.0, 0.0), (0.0, 0.3, 0.0), (0.3, -0.2, 0.0), (-0.2, 0.0, 0.0)])
def test_straight_line_odometry_is_exact_without_noise(twist):
    run, start = _noiseless_run(twist)
    loc = Localizer(_params(), KIN, None, start, 0.0, CPR)
    out = run_localizer(run, loc)
    end, truth = loc.estimate(5.0), run.truth(5.0)
    assert truth.distance_to(start) > 0.5  # it did move
    assert end.pose.distance_to(truth) < 1e-3  # encoder quantisation: 0.23 mm per count
    assert abs(end.pose.yaw - truth.yaw) < 1e-4
    assert out["figures"]["loc_max_error_m"] < 2e-3  # and along the way
    assert end.twist.is_zero(1e-6) and end.healthy


@pytest.mark.parametrize("wz", [1.0, -1.5])
@pytest.mark.parametrize("estimate_bias", [True, False])
def test_in_place_rotation_is_exact_without_noise(wz, estimate_bias):
    run, start = _noiseless_run((0.0, 0.0, wz))
    loc = Localizer(_params(estimate_gyro_bias=estimate_bias), KIN, None, start, 0.0, CPR)
    run_localizer(run, loc)
    end, truth = loc.estimate(5.0), run.truth(5.0)
    assert abs(wz) * 3.0 > 2.9  # three radians or more turned
    assert end.pose.distance_to(truth) < 1e-3
    # within one encoder count of yaw (the bias state learns a little from quantised rates)
    assert abs(end.pose.yaw - truth.yaw) < COUNT_YAW_RAD


def test_wheel_odometry_first_sample_wrap_and_reset():
    odo = WheelOdometry(KIN, CPR, wrap_counts=65536)
    assert isinstance(odo.update(_ws(0.0, [65530, 10, 65530, 10])), OdomReject)
    # +10 counts on every wheel across the wrap of the 16-bit counter: pure forward motion
    out = odo.update(_ws(0.02, [4, 20, 4, 20]))
    assert isinstance(out, OdomTwist)
    v = 0.0485 * 10 * 2 * math.pi / CPR / 0.02
    np.testing.assert_allclose(out.twist, [v, 0.0, 0.0], atol=1e-12)
    assert out.stamp == pytest.approx(0.01)  # the interval's midpoint
    # a counter reset (MCU reboot) is implausible, not a 50 m/s lurch
    odo2 = WheelOdometry(KIN, CPR)
    odo2.update(_ws(0.0, [100000, 100000, 100000, 100000]))
    assert odo2.update(_ws(0.02, [0, 0, 0, 0])).reason == "implausible"
    assert odo2.update(_ws(0.01, [0, 0, 0, 0])).reason == "out_of_order"
    assert odo2.update(_ws(1.0, [0, 0, 0, 0])).reason == "gap"


# gating ------------------------------------------------------------------------------------------
def _settled(loc: Localizer, t_end: float, dt: float = 0.02) -> float:
    """Feed a robot standing still (wheels + gyro) up to ``t_end``."""
    t = 0.0
    while t < t_end - 1e-9:
        t += dt
        loc.on_wheel_state(_ws(t, [0, 0, 0, 0]))
        loc.on_imu(_imu(t, 0.0))
    return t


def test_gate_rejects_a_one_metre_jump_and_accepts_a_small_correction():
    loc = Localizer(_params(), KIN, None, Pose2D(1.0, 1.0, 0.0), 0.0, CPR)
    t = _settled(loc, 1.0)
    cov = np.diag([0.02, 0.02, 0.01]) ** 2
    loc.on_pose(Pose2D(1.0, 1.0, 0.0), cov, t)  # tighten the pose first
    before = loc.estimate(t)
    loc.on_pose(Pose2D(2.0, 1.0, 0.0), cov, t)  # a 1 m jump
    after = loc.estimate(t)
    assert loc.stats()["gated_measurements"] == 1
    assert loc.stats()["gated_by_kind"] == {"pose": 1}
    assert after.pose.distance_to(before.pose) < 1e-9
    loc.on_pose(Pose2D(1.01, 1.0, 0.0), cov, t)  # 1 cm: fused
    assert loc.stats()["gated_measurements"] == 1
    assert loc.estimate(t).pose.x > 1.002


def test_gate_rejects_a_gyro_spike_but_not_a_persistent_rate():
    loc = Localizer(_params(), KIN, None, Pose2D(), 0.0, CPR)
    t = _settled(loc, 1.0)
    loc.on_imu(_imu(t + 0.005, 5.0))  # 5 rad/s while the wheels say still
    assert loc.stats()["gated_measurements"] == 1
    assert abs(loc.estimate().twist.wz) < 1e-3
    # gating off: the same spike is fused
    loc2 = Localizer(_params(gating=False), KIN, None, Pose2D(), 0.0, CPR)
    t = _settled(loc2, 1.0)
    loc2.on_imu(_imu(t + 0.005, 5.0))
    assert loc2.stats()["gated_measurements"] == 0
    assert loc2.estimate().twist.wz + loc2.estimate().gyro_bias_radps > 1.0


def test_yaw_residuals_are_wrapped_across_the_branch_cut():
    loc = Localizer(_params(), KIN, None, Pose2D(1.0, 1.0, math.pi - 0.01), 0.0, CPR)
    t = _settled(loc, 0.5)
    cov = np.diag([0.05, 0.05, 0.02]) ** 2
    loc.on_pose(Pose2D(1.0, 1.0, -math.pi + 0.01), cov, t)  # 0.02 rad away, the short way round
    est = loc.estimate(t)
    assert loc.stats()["pose_fused"] == 1 and loc.stats()["gated_measurements"] == 0
    assert abs(abs(est.pose.yaw) - math.pi) < 0.01  # moved towards +-pi, not through 0


# out of order ------------------------------------------------------------------------------------
def _moving_stream(n=150):
    wheel = KIN.inverse_array(np.array([0.3, 0.1, 0.4]))
    msgs = []
    for k in range(1, n + 1):
        t = 0.02 * k
        counts = np.floor(wheel * t * CPR / (2 * math.pi)).astype(np.int64)
        msgs.append(("wheel", _ws(t, counts, wheel)))
        # (stamps off the odometry's interval midpoints: equal stamps fuse in arrival order)
        msgs.append(("imu", _imu(t - 0.013, 0.4 + 0.01 * math.sin(7 * t))))
        msgs.append(("imu", _imu(t - 0.003, 0.4 + 0.01 * math.sin(7 * t))))
    return msgs


def _feed(loc, msgs):
    for kind, m in msgs:
        (loc.on_wheel_state if kind == "wheel" else loc.on_imu)(m)


def test_out_of_order_within_the_window_equals_in_order():
    msgs = _moving_stream()
    ordered = Localizer(_params(), KIN, None, Pose2D(), 0.0, CPR)
    _feed(ordered, sorted(msgs, key=lambda km: km[1].stamp))
    # the same messages, the gyro delayed by up to 0.2 s (inside the 0.5 s window)
    rng = np.random.default_rng(3)
    arrival = [m.stamp + (rng.uniform(0, 0.2) if k == "imu" else 0.0) for k, m in msgs]
    shuffled = [msgs[i] for i in np.argsort(arrival, kind="stable")]
    late = Localizer(_params(), KIN, None, Pose2D(), 0.0, CPR)
    _feed(late, shuffled)
    a, b = ordered.estimate(3.0), late.estimate(3.0)
    assert late.stats()["out_of_order"] > 50
    assert late.stats()["dropped_old"] == 0
    np.testing.assert_allclose(b.pose.as_array(), a.pose.as_array(), atol=1e-9)
    np.testing.assert_allclose(b.cov, a.cov, atol=1e-12)


def test_the_result_does_not_depend_on_when_the_estimate_is_asked_for():
    # measurements are queued and fused in stamp order when the estimate is asked for, the gyro
    # samples in groups: asking after every message or only at the end gives the same filter
    run = SyntheticRun(LAB_SCENE, TwistProfile(Pose2D(2.0, 2.0, 0.3), (0.3, 0.1, 0.5), 0.5, 1.5),
                       KIN, SensorSpec(), duration_s=3.0, seed=4)
    msgs = [(k, m) for _, k, m in run.events() if k != "scan"]
    often = Localizer(_params(), KIN, None, Pose2D(2.0, 2.0, 0.3), 0.0, CPR)
    rarely = Localizer(_params(), KIN, None, Pose2D(2.0, 2.0, 0.3), 0.0, CPR)
    for kind, m in msgs:
        (often.on_wheel_state if kind == "wheel" else often.on_imu)(m)
        often.estimate()
        (rarely.on_wheel_state if kind == "wheel" else rarely.on_imu)(m)
    a, b = often.estimate(3.0), rarely.estimate(3.0)
    assert often.stats()["gyro_fused"] == rarely.stats()["gyro_fused"] > 250
    np.testing.assert_allclose(b.pose.as_array(), a.pose.as_array(), atol=1e-9)
    np.testing.assert_allclose(b.cov, a.cov, atol=1e-12)
    assert a.pose.distance_to(run.truth(3.0)) < 0.02


def test_grouped_gyro_samples_track_a_turn_as_well_as_single_samples():
    traj = TwistProfile(Pose2D(2.0, 2.0, 0.0), (0.2, 0.0, 1.2), 0.7, 2.0)
    run = SyntheticRun(LAB_SCENE, traj, KIN, SensorSpec(), duration_s=4.0, seed=6)
    yaw_err = {}
    for width in (0.0, 0.05):
        loc = Localizer(_params(gyro_batch_s=width), KIN, None, traj.start, 0.0, CPR)
        out = run_localizer(run, loc)
        yaw_err[width] = max(abs(math.remainder(e.pose.yaw - t.yaw, 2 * math.pi))
                             for e, t in zip(out["estimates"], out["truths"], strict=True))
    assert yaw_err[0.05] < 0.02  # (noisy gyro and odometry, no scans: mostly the bias settling)
    assert yaw_err[0.05] < yaw_err[0.0] + 2 * COUNT_YAW_RAD


def test_measurements_older_than_the_window_are_dropped_and_counted():
    loc = Localizer(_params(history_s=0.3), KIN, None, Pose2D(), 0.0, CPR)
    t = _settled(loc, 2.0)
    before = loc.estimate(t)
    loc.on_imu(_imu(t - 0.5, 3.0))
    assert loc.stats()["dropped_old"] == 1
    assert loc.estimate(t).twist == before.twist


def test_a_single_far_future_stamp_is_rejected_but_a_real_clock_jump_is_followed():
    loc = Localizer(_params(), KIN, None, Pose2D(), 0.0, CPR)
    t = _settled(loc, 1.0)
    loc.on_imu(_imu(1e6, 0.0))
    assert loc.stats()["rejected_bad_stamp"] == 1
    loc.on_imu(_imu(t + 0.01, 0.0))  # normal service resumes
    assert loc.stats()["gyro_fused"] >= 50
    for k in range(3):  # three agreeing stamps 10 s later: time really moved on
        loc.on_imu(_imu(t + 10.0 + 0.01 * k, 0.0))
    assert loc.stats()["time_jumps_accepted"] == 1


def test_the_same_message_handed_over_twice_is_counted_once():
    run = SyntheticRun(LAB_SCENE, TwistProfile(Pose2D(2.0, 2.0, 0.3), (0.3, 0.0, 0.2), 0.5, 2.0),
                       KIN, SensorSpec(), duration_s=2.0, seed=9)
    msgs = [(k, m) for _, k, m in run.events()]
    once = Localizer(LocalizationParams(), KIN, LAB, Pose2D(2.0, 2.0, 0.3), 0.0, CPR)
    twice = Localizer(LocalizationParams(), KIN, LAB, Pose2D(2.0, 2.0, 0.3), 0.0, CPR)

    def handlers(loc):
        return {"wheel": loc.on_wheel_state, "imu": loc.on_imu, "scan": loc.on_scan}

    for kind, m in msgs:
        handlers(once)[kind](m)
        handlers(twice)[kind](m)
        handlers(twice)[kind](m)  # a loop that polls faster than the sensor publishes
    assert twice.stats()["duplicates"] == len(msgs)
    assert twice.stats()["scan_match_accepted"] == once.stats()["scan_match_accepted"] > 10
    np.testing.assert_allclose(twice.estimate(2.0).cov, once.estimate(2.0).cov, atol=1e-15)
    np.testing.assert_allclose(twice.estimate(2.0).pose.as_array(), once.estimate(2.0).pose.as_array(),
                               atol=1e-12)


# garbage -----------------------------------------------------------------------------------------
def test_ten_thousand_random_updates_with_garbage_keep_the_covariance_positive_definite():
    rng = np.random.default_rng(42)
    grid = LAB
    params = dataclasses.replace(LocalizationParams(), scan_match=dataclasses.replace(
        LocalizationParams().scan_match, max_iterations=4, search_when_std_m=1e9, search_when_std_rad=1e9))
    loc = Localizer(params, KIN, grid, Pose2D(2.0, 2.0, 0.0), 0.0, CPR)
    t = 0.0
    counts = np.zeros(4, dtype=np.int64)
    angles = np.linspace(-math.pi, math.pi, 90, endpoint=False)
    bad = [np.nan, np.inf, -np.inf, 1e300, -1e300]
    for i in range(10_000):
        t += rng.uniform(0.0, 0.02)
        stamp = t
        u = rng.random()
        if u < 0.05:
            stamp = rng.choice([np.nan, np.inf, t - rng.uniform(0, 5), t + rng.uniform(0, 1e4)])
        kind = rng.integers(0, 4)
        if kind == 0:
            counts = counts + rng.integers(-20, 20, 4)
            if rng.random() < 0.05:
                counts = rng.integers(-2**62, 2**62, 4)
            loc.on_wheel_state(_ws(stamp, counts))
        elif kind == 1:
            g = rng.normal(0.0, 0.5) if rng.random() > 0.1 else rng.choice(bad)
            mag = rng.normal(0, 5e-5, 3) if rng.random() > 0.5 else None
            loc.on_imu(_imu(stamp, g, mag))
        elif kind == 2:
            pose = Pose2D(*(rng.normal(2.0, 1.0, 3) if rng.random() > 0.1 else [0.0, 0.0, 0.0]))
            cov = rng.normal(0, 0.1, (3, 3))
            cov = cov @ cov.T if rng.random() > 0.2 else cov  # sometimes not a covariance
            if rng.random() < 0.05:
                cov[0, 0] = rng.choice(bad)
            loc.on_pose(pose, cov, stamp)
        elif rng.random() < 0.05:  # scans are slow: a few hundred of them
            ranges = rng.uniform(0.0, 15.0, angles.size)
            ranges[rng.random(angles.size) < 0.2] = np.nan
            loc.on_scan(LaserScan(stamp, angles, ranges, np.linspace(0, 0.1, angles.size)))
        est = loc.estimate()
        assert np.isfinite(est.cov).all() and np.isfinite(est.pose.as_array()).all()
        if i % 10 == 0:
            assert np.allclose(est.cov, est.cov.T)
            assert np.linalg.eigvalsh(est.cov)[0] > 0
    st = loc.stats()
    assert st["rejected_nonfinite"] > 100 and st["dropped_old"] > 10 and st["rejected_bad_stamp"] > 10


def test_nan_scan_and_nan_pose_never_reach_the_state():
    loc = Localizer(LocalizationParams(), KIN, LAB, Pose2D(2.0, 2.0, 0.0), 0.0, CPR)
    t = _settled(loc, 0.5)
    before = loc.estimate(t)
    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    loc.on_scan(LaserScan(t, angles, np.full(360, np.nan), np.zeros(360)))
    loc.on_pose(Pose2D(np.nan, 0.0, 0.0), np.eye(3), t)
    loc.on_pose(Pose2D(2.0, 2.0, 0.0), np.full((3, 3), np.inf), t)
    st = loc.stats()
    assert st["rejected_nonfinite"] == 2
    assert st["scan_match_rejected"] == 1 and st["scan_match_reasons"] == {"few_points": 1}
    np.testing.assert_allclose(loc.estimate(t).pose.as_array(), before.pose.as_array(), atol=1e-12)


# health ------------------------------------------------------------------------------------------
def test_unhealthy_without_wheel_odometry_and_healthy_again_after_it_returns():
    traj = EllipsePatrol()
    run = SyntheticRun(LAB_SCENE, traj, KIN, SensorSpec(), duration_s=8.0, seed=5)
    loc = Localizer(LocalizationParams(odom_timeout_s=0.5), KIN, LAB, traj.start, 0.0, CPR)
    seen = {}
    for arrival, kind, msg in run.events():
        if kind == "wheel" and 3.0 <= msg.stamp < 4.0:
            continue  # the motor MCU goes quiet for a second
        {"wheel": loc.on_wheel_state, "imu": loc.on_imu, "scan": loc.on_scan}[kind](msg)
        for t in (2.9, 3.9, 6.0):
            if t not in seen and arrival >= t:
                seen[t] = loc.estimate(t)
    assert seen[2.9].healthy
    assert not seen[3.9].healthy and "no wheel odometry" in seen[3.9].reason
    assert seen[6.0].healthy, seen[6.0].reason
    assert seen[6.0].pose.distance_to(run.truth(6.0)) < 0.02


def test_unhealthy_when_uncertainty_grows_too_large():
    loc = Localizer(_params(max_position_std_m=0.15), KIN, None, Pose2D(), 0.0, CPR)
    wheel = KIN.inverse_array(np.array([0.5, 0.0, 0.0]))
    t, healthy_at_start = 0.0, None
    for k in range(1, 3000):  # driving for a minute on odometry and gyro only
        t = 0.02 * k
        loc.on_wheel_state(_ws(t, np.floor(wheel * t * CPR / (2 * math.pi)), wheel))
        loc.on_imu(_imu(t, 0.0))
        if k == 10:
            healthy_at_start = loc.estimate(t).healthy
    est = loc.estimate(t)
    assert healthy_at_start
    assert not est.healthy and "uncertainty" in est.reason


def test_unhealthy_when_scan_matching_fails_for_too_long():
    p = dataclasses.replace(LocalizationParams(), scan_match_timeout_s=1.0)
    loc = Localizer(p, KIN, LAB, Pose2D(2.0, 2.0, 0.0), 0.0, CPR)
    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    rng = np.random.default_rng(0)
    t = 0.0
    for k in range(1, 101):
        t = 0.02 * k
        loc.on_wheel_state(_ws(t, [0, 0, 0, 0]))
        loc.on_imu(_imu(t, 0.0))
        if k % 5 == 0:  # a lidar seeing something else entirely
            loc.on_scan(LaserScan(t, angles, rng.uniform(0.2, 0.6, 360), np.zeros(360)))
    est = loc.estimate(t)
    assert loc.stats()["scan_match_rejected"] == 20 and loc.stats()["scan_match_accepted"] == 0
    assert not est.healthy and "scan match" in est.reason


def test_reset_restarts_at_the_given_pose_and_drops_older_measurements():
    loc = Localizer(_params(), KIN, None, Pose2D(), 0.0, CPR)
    t = _settled(loc, 1.0)
    loc.reset(Pose2D(3.0, 4.0, 1.0), t)
    est = loc.estimate(t)
    assert est.pose == Pose2D(3.0, 4.0, 1.0) and est.twist.is_zero()
    assert est.position_std_m == pytest.approx(LocalizationParams().initial_std_m)
    loc.on_imu(_imu(t - 0.1, 1.0))
    assert loc.stats()["dropped_old"] == 1


# magnetometer ------------------------------------------------------------------------------------
def _mag_setup():
    field = (2.0e-5, -1.0e-5, -4.0e-5)  # world field; north at atan2(-1, 2) in the map frame
    hard = (3e-6, -2e-6, 1e-6)
    soft = (1.1, 0.05, 0.0, 0.05, 0.9, 0.0, 0.0, 0.0, 1.0)
    mp = dataclasses.replace(LocalizationParams().magnetometer, hard_iron_T=hard,
                             soft_iron=soft,
                             map_north_rad=math.atan2(field[1], field[0]),
                             field_norm_T=float(np.linalg.norm(field)))
    return field, hard, soft, mp


def test_magnetometer_yaw_from_a_hard_and_soft_iron_calibration():
    field, hard, soft, mp = _mag_setup()
    cal = MagCalibration.from_params(mp)
    spec = dataclasses.replace(SensorSpec().noiseless(), mag_field_T=field, mag_hard_iron_T=hard,
                               mag_soft_iron=soft)
    traj = TwistProfile(Pose2D(1.0, 1.0, 0.0), (0.0, 0.0, 1.0), 1.0, 3.0)
    run = SyntheticRun(LAB_SCENE, traj, KIN, spec, duration_s=5.0)
    for t in np.linspace(0.0, 5.0, 23):
        yaw, why = cal.yaw(run.imu_sample(t).mag)
        assert why == "" and abs(math.remainder(yaw - run.truth(t).yaw, 2 * math.pi)) < 1e-9
    assert cal.yaw(np.array(hard) + 3e-4)[1] == "disturbed"  # a field 10x too strong
    assert MagCalibration.from_params(LocalizationParams().magnetometer) is None


def test_magnetometer_corrects_yaw_only_when_enabled_and_calibrated():
    field, hard, soft, mp = _mag_setup()
    spec = dataclasses.replace(SensorSpec().noiseless(), scan_rate_hz=1.0, mag_field_T=field,
                               mag_hard_iron_T=hard, mag_soft_iron=soft)
    traj = TwistProfile(Pose2D(1.0, 1.0, 0.2), (0.0, 0.0, 0.0), 1.0, 1.0)
    run = SyntheticRun(LAB_SCENE, traj, KIN, spec, duration_s=3.0)
    wrong = Pose2D(1.0, 1.0, 0.35)  # 0.15 rad off
    on = Localizer(_params(use_magnetometer=True, magnetometer=mp), KIN, None, wrong, 0.0, CPR)
    run_localizer(run, on)
    assert abs(on.estimate(3.0).pose.yaw - 0.2) < 0.01 and on.stats()["mag_fused"] > 100
    uncal = Localizer(_params(use_magnetometer=True), KIN, None, wrong, 0.0, CPR)
    run_localizer(run, uncal)
    assert uncal.stats()["mag_fused"] == 0 and uncal.stats()["mag_uncalibrated"] > 100
    assert abs(uncal.estimate(3.0).pose.yaw - 0.35) < 1e-3
    off = Localizer(_params(magnetometer=mp), KIN, None, wrong, 0.0, CPR)  # calibrated, not enabled
    run_localizer(run, off)
    assert off.stats()["mag_fused"] == 0 and abs(off.estimate(3.0).pose.yaw - 0.35) < 1e-3


# config and figures ------------------------------------------------------------------------------
def test_params_load_from_yaml_with_nested_sections_and_one_line_errors():
    ctx = Context("robot.yaml")
    p = load_section(LocalizationParams, {"gyro_z_std_radps": 0.02, "scan_match": {"robust_scale_m": 0.05},
                                          "magnetometer": {"hard_iron_T": [1e-6, 0, 0]}}, ctx, "localization")
    assert p.gyro_z_std_radps == 0.02 and p.scan_match.robust_scale_m == 0.05 and p.magnetometer.calibrated
    with pytest.raises(ConfigError, match=r"robot.yaml: localization.scan_match.robust_scale: expected a known key"):
        load_section(LocalizationParams, {"scan_match": {"robust_scale": 1}}, ctx, "localization")
    with pytest.raises(ConfigError, match=r"localization.gate_probability: expected a number > 0.5 and < 1"):
        load_section(LocalizationParams, {"gate_probability": 1.5}, ctx, "localization")
    with pytest.raises(ConfigError, match=r"localization.scan_match.inlier_m"):
        load_section(LocalizationParams, {"scan_match": {"inlier_m": 0.5, "outlier_m": 0.3}}, ctx, "localization")
    with pytest.raises(ConfigError, match=r"localization.magnetometer.soft_iron: expected a list of 9"):
        load_section(LocalizationParams, {"magnetometer": {"soft_iron": [1, 0, 0]}}, ctx, "localization")


def test_localization_metrics_from_estimate_truth_pairs():
    truths = [Pose2D(0, 0, 0), Pose2D(1, 0, 3.1), Pose2D(2, 0, 0)]
    ests = [Pose2D(0, 0.03, 0), Pose2D(1, 0, -3.1), Pose2D(2.04, 0, 0)]
    f = localization_metrics(ests, truths)
    assert f["loc_rmse_m"] == pytest.approx(math.sqrt((0.03 ** 2 + 0.04 ** 2) / 3))
    assert f["loc_yaw_rmse_rad"] == pytest.approx(math.sqrt((2 * math.pi - 6.2) ** 2 / 3))
    assert f["loc_final_error_m"] == pytest.approx(0.04)
    with pytest.raises(ValueError):
        localization_metrics(ests[:2], truths)
