"""The calibration's estimation on synthetic data (no simulator, no devices)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robotnav.calibration import imu, lidar_mount, odometry
from robotnav.calibration.errors import CalibrationFailed
from robotnav.core.types import Pose2D


def test_gyro_bias_is_the_still_mean_with_a_std():
    rng = np.random.default_rng(1)
    bias = np.array([0.003, -0.002, 0.0045])
    est = imu.gyro_bias(bias + 0.003 * rng.standard_normal((2000, 3)))
    assert est.value == pytest.approx(bias, abs=3e-4)
    assert np.all(est.std > 0) and np.all(est.std < 3e-4)
    with pytest.raises(CalibrationFailed):
        imu.gyro_bias(np.zeros((10, 3)))


def test_accel_offsets_are_separated_from_a_tilted_floor():
    b = np.array([0.07, -0.04, 0.1])
    tilt = np.array([0.05, 0.02])  # m/s^2 of gravity along the floor, world frame
    heads = np.array([0.0, math.pi / 2, math.pi, 3 * math.pi / 2])
    means = []
    for psi in heads:
        c, s = math.cos(psi), math.sin(psi)
        means.append([b[0] + c * tilt[0] + s * tilt[1], b[1] - s * tilt[0] + c * tilt[1], imu.GRAVITY_MPS2 + b[2]])
    est, t = imu.accel_offsets(np.array(means), heads, np.full((4, 3), 1e-3))
    assert est.value == pytest.approx(b, abs=1e-6)
    assert t == pytest.approx(tilt, abs=1e-6)
    # one heading cannot tell the floor from the sensor
    with pytest.raises(CalibrationFailed):
        imu.accel_offsets(np.array(means[:1] * 2), np.array([0.0, 0.01]), np.full((2, 3), 1e-3))


def _mag_samples(hard, soft, field=(2.2e-5, 0.0, -4.0e-5), turn=2 * math.pi, n=1200, noise=3e-7, seed=0):
    rng = np.random.default_rng(seed)
    yaw = np.linspace(0.0, turn, n)
    fx, fy, fz = field
    body = np.stack([np.cos(yaw) * fx + np.sin(yaw) * fy, -np.sin(yaw) * fx + np.cos(yaw) * fy,
                     np.full(n, fz)], axis=1)
    raw = body @ np.asarray(soft).T + np.asarray(hard) + noise * rng.standard_normal((n, 3))
    return raw, yaw


def test_magnetometer_ellipse_fit_recovers_hard_iron_and_the_soft_iron_block():
    hard = np.array([12e-6, -7e-6, 3e-6])
    soft = np.array([[1.1, 0.06, 0.0], [0.06, 0.88, 0.0], [0.0, 0.0, 1.0]])
    raw, yaw = _mag_samples(hard, soft, turn=1.4 * 2 * math.pi)  # uneven coverage: the mean is not the centre
    fit = imu.magnetometer(raw, yaw)
    assert fit.hard_iron_xy == pytest.approx(hard[:2], abs=0.05 * np.linalg.norm(hard))
    assert np.all(fit.hard_iron_xy_std > 0)
    WS = fit.soft_iron_xy @ soft[:2, :2]
    assert WS / WS[0, 0] == pytest.approx(np.eye(2), abs=0.01)  # the correction, up to scale
    assert np.linalg.det(fit.soft_iron_xy) == pytest.approx(1.0)
    assert fit.radius_T == pytest.approx(2.2e-5 * math.sqrt(np.linalg.det(soft[:2, :2])), rel=0.01)


def test_magnetometer_refuses_too_little_turn_and_no_field():
    raw, yaw = _mag_samples(np.zeros(3), np.eye(3), turn=math.pi)
    with pytest.raises(CalibrationFailed, match="turned"):
        imu.magnetometer(raw, yaw)
    raw, yaw = _mag_samples(np.zeros(3), np.eye(3), field=(0.0, 0.0, 0.0), noise=0.0)
    with pytest.raises(CalibrationFailed, match="magnetometer"):
        imu.magnetometer(raw, yaw)


def test_odometry_radius_and_lever_from_runs():
    r_true, r_bel, lev_true, lev_bel = 0.0500, 0.0485, 0.196, 0.2
    k = r_true / r_bel
    runs = []
    x = 1.0
    for sign in (1, -1, 1, -1):  # 0.5 m by the encoders, k * 0.5 m in truth
        runs.append(odometry.Run("straight", (sign * 0.5, 0.0, 0.0), (x, 1.0, 0.0), (x + sign * 0.5 * k, 1.0, 0.0),
                                 0.002, 0.002))
        x += sign * 0.5 * k
    # encoder turn (believed) = true turn * (r_bel / lev_bel) / (r_true / lev_true)
    for sign in (1, -1):
        true = sign * 2 * math.pi
        enc = true * (r_bel / lev_bel) / (r_true / lev_true)
        runs.append(odometry.Run("spin", (0.0, 0.0, enc), (x, 1.0, 0.3), (x, 1.0, 0.3 + math.remainder(true, 2 * math.pi)),
                                 0.002, 0.002))
    est = odometry.estimate(runs, r_bel, lev_bel)
    assert est.wheel_radius_m == pytest.approx(r_true, rel=1e-6)
    assert est.lever_m == pytest.approx(lev_true, rel=1e-6)
    assert est.wheel_radius_m_std > 0 and est.lever_m_std > 0
    assert odometry.radius_from_measured(1.0, 1.02, 0.05)[0] == pytest.approx(0.051)


def test_lidar_mount_from_matched_poses():
    true_mount = Pose2D(0.05, -0.03, math.radians(2.0))
    believed = Pose2D(0.0, 0.0, 0.0)
    E = true_mount.compose(believed.inverse())

    def matched(p: Pose2D) -> np.ndarray:  # what scan matching with the believed mount returns
        return p.compose(E).as_array()

    legs = []
    p = Pose2D(2.0, 2.0, 0.4)
    for sign in (1, -1):
        q = Pose2D(p.x + sign * 0.5 * math.cos(p.yaw), p.y + sign * 0.5 * math.sin(p.yaw), p.yaw)
        legs.append((matched(p), matched(q), sign))
        p = q
    stops = np.array([matched(Pose2D(p.x, p.y, p.yaw + k * math.pi / 4)) for k in range(8)])
    est = lidar_mount.estimate(legs, stops, believed, 0.002, 0.002)
    assert est.mount.x == pytest.approx(true_mount.x, abs=1e-6)
    assert est.mount.y == pytest.approx(true_mount.y, abs=1e-6)
    assert est.mount.yaw == pytest.approx(true_mount.yaw, abs=1e-6)
    assert est.centre_xy == pytest.approx((p.x, p.y), abs=1e-6)
    with pytest.raises(CalibrationFailed):
        lidar_mount.estimate(legs, stops[:2], believed, 0.002, 0.002)
