"""The simulator's truth and the config's calibration: the sensors follow sim.truth while the
stack believes the config; the config applies a calibration file where the stack reads it."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from drivers.base import DriverDeps
from drivers.imu.calibration import ImuCalibration
from drivers.imu.sim import SimImu
from drivers.lidar.sim import SimLidar
from robotnav.config import imu_calibration, load_config
from robotnav.core.clock import SimClock
from robotnav.core.errors import ConfigError
from robotnav.core.types import Pose2D
from robotnav.maps.generate import Canvas
from robotnav.runtime.wiring import driver_deps
from robotnav.sim.params import SimParams, SimTruth
from robotnav.sim.world import RobotSpec, World

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def _world(truth: SimTruth) -> tuple[SimClock, World]:
    grid = Canvas(6.0, 4.0, 0.05).border(0.1).grid()
    spec = RobotSpec(0.18, "mecanum", 0.0485, 0.095, 0.105, 30.0, 1320)
    return SimClock(), World(grid, spec, Pose2D(2.0, 2.0, 0.0), params=SimParams(wheel_slip_std=0.0, truth=truth),
                             rng=np.random.default_rng(0))


def _scan(truth: SimTruth, **params):
    clock, world = _world(truth)
    lidar = SimLidar(SimLidar.Params(range_noise_frac=0.0, dropout_prob=0.0, **params), DriverDeps(clock, world=world))
    return lidar._measure(0.0)


def test_the_lidar_casts_from_the_true_mount_and_reports_the_believed_one():
    turned = _scan(SimTruth(lidar_mount_yaw_rad=0.3))
    assert turned.mount == Pose2D(0.0, 0.0, 0.0)  # what the stack believes
    assert np.allclose(turned.ranges, _scan(SimTruth(), mount_yaw_rad=0.3).ranges)  # where it really points
    assert not np.allclose(turned.ranges, _scan(SimTruth()).ranges)


def _imu_mean(truth: SimTruth, calibration: ImuCalibration | None = None, seconds: float = 2.0):
    clock, world = _world(truth)
    imu = SimImu(SimImu.Params(), DriverDeps(clock, world=world, rng=np.random.default_rng(1),
                                             imu_calibration=calibration))
    imu.open()
    samples = []
    for _ in range(int(seconds / world.dt_s)):
        clock.sleep_until(world.t + world.dt_s)
        world.step()
        samples += imu.read_samples()
    imu.close()
    return np.mean([s.gyro for s in samples], axis=0), np.mean([s.mag for s in samples], axis=0)


def test_the_imu_follows_the_truth_and_applies_the_calibration():
    truth = SimTruth(gyro_bias_radps=(0.02, -0.01, 0.03), mag_hard_iron_uT=(30.0, 0.0, 0.0))
    gyro, mag = _imu_mean(truth)
    assert gyro == pytest.approx([0.02, -0.01, 0.03], abs=1e-3)
    gyro_c, mag_c = _imu_mean(truth, ImuCalibration(gyro_bias_radps=(0.02, -0.01, 0.03),
                                                    mag_hard_iron_T=(30e-6, 0.0, 0.0)))
    assert gyro_c == pytest.approx([0.0, 0.0, 0.0], abs=1e-3)
    assert mag[0] - mag_c[0] == pytest.approx(30e-6, rel=1e-3)


def test_the_robot_spec_follows_the_truth(tmp_path):
    data = yaml.safe_load((ROOT / "config" / "sim.yaml").read_text())
    data["sim"]["truth"] = {"wheel_radius_m": 0.05, "lx_m": 0.1}
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    cfg = load_config(p)
    spec = RobotSpec.from_config(cfg)
    assert (spec.wheel_radius_m, spec.lx_m, spec.ly_m) == (0.05, 0.1, 0.105)
    assert cfg.geometry.wheel_radius_m == 0.0485  # the stack still believes the config


def _with_calibration(tmp_path, calibration, name="c.yaml"):
    data = yaml.safe_load((ROOT / "config" / "sim.yaml").read_text())
    data["calibration"] = calibration
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def test_a_calibration_file_reaches_geometry_lidar_and_imu(tmp_path):
    (tmp_path / "cal.yaml").write_text(yaml.safe_dump({
        "odometry": {"wheel_radius_m": 0.05, "lever_m": 0.21},
        "lidar": {"mount_x_m": 0.02, "mount_y_m": -0.01, "mount_yaw_rad": 0.03},
        "imu": {"gyro_bias_radps": [0.001, 0.002, 0.003], "mag_hard_iron_uT": [5.0, -2.0, None]}}))
    cfg = load_config(_with_calibration(tmp_path, {"file": "cal.yaml"}))  # relative to the config
    g = cfg.geometry
    assert g.wheel_radius_m == 0.05 and g.lx_m + g.ly_m == pytest.approx(0.21)
    lp = cfg.drivers.lidar.params
    assert (lp.mount_x_m, lp.mount_y_m, lp.mount_yaw_rad) == (0.02, -0.01, 0.03)
    cal = imu_calibration(cfg)
    assert cal is not None and cal.mag_hard_iron_T == pytest.approx((5e-6, -2e-6, 0.0))
    deps = driver_deps(cfg, "imu", SimClock())
    assert deps.imu_calibration is not None and deps.imu_calibration.gyro_bias_radps == (0.001, 0.002, 0.003)
    assert cfg.localization.magnetometer.calibrated
    # inline, the same
    inline = load_config(_with_calibration(tmp_path, {"odometry": {"wheel_radius_m": 0.05}}, "i.yaml"))
    assert inline.geometry.wheel_radius_m == 0.05 and inline.geometry.lx_m == 0.095


@pytest.mark.parametrize("calibration, needle", [
    ({"file": "missing.yaml"}, "missing.yaml"),
    ({"file": "cal.yaml", "odometry": {"wheel_radius_m": 0.05}}, "calibration"),
    ({"odometry": {"wheel_radius_m": -1}}, "calibration.odometry.wheel_radius_m"),
    ({"lidar": {"mount_x_m": 0.0}}, "calibration.lidar.mount_y_m"),
    ({"odometry": {"wheel_radius_m": 0.001 + 0.005}}, "max_wheel_speed_radps"),  # too small for max_vx
])
def test_a_bad_calibration_is_one_line_naming_the_key(tmp_path, calibration, needle):
    (tmp_path / "cal.yaml").write_text("odometry: {wheel_radius_m: 0.05}\n")
    with pytest.raises(ConfigError) as e:
        load_config(_with_calibration(tmp_path, calibration))
    assert needle in str(e.value) and "\n" not in str(e.value)


def test_a_bad_calibration_file_is_refused_before_the_robot_moves(tmp_path, capsys):
    from robotnav.cli import main

    bad = tmp_path / "cal.yaml"
    bad.write_text("odometry: {wheel_radius_m: lots}\n")
    rc = main(["calibrate", "imu", "--config", str(ROOT / "config" / "sim.yaml"), "--out", str(bad)])
    err = capsys.readouterr().err
    assert rc == 2 and "wheel_radius_m" in err
    assert bad.read_text() == "odometry: {wheel_radius_m: lots}\n"


def test_the_mpu9250_driver_applies_the_configs_calibration():
    from drivers.imu import registers as R
    from drivers.imu.fake_smbus import ConstantMotion, FakeMpu9250
    from drivers.imu.mpu9250 import Mpu9250

    clock = SimClock()
    bus = FakeMpu9250(ConstantMotion(accel=(0.0, 0.0, R.GRAVITY_MPS2), gyro=(0.01, -0.02, 0.03),
                                     mag=(12e-6, 0.0, -40e-6)), clock=clock)
    cal = ImuCalibration(gyro_bias_radps=(0.01, -0.02, 0.03))
    imu = Mpu9250(Mpu9250.Params(reset_wait_s=0.0), DriverDeps(clock, smbus=bus, threaded=False, imu_calibration=cal))
    with imu:
        out = []
        for _ in range(3):
            clock.advance(0.01)
            out += imu.read_samples()
    assert out and out[-1].gyro == pytest.approx([0.0, 0.0, 0.0], abs=1e-3)


def test_the_mpu9250_applies_a_base_link_calibration_after_a_tilted_mount():
    # `robotnav calibrate imu` measures in base_link; a chip mounted upside down and turned must
    # have those terms applied after its mount rotation, not in the chip's frame.
    from scipy.spatial.transform import Rotation

    from drivers.imu import registers as R
    from drivers.imu.fake_smbus import ConstantMotion, FakeMpu9250
    from drivers.imu.mpu9250 import Mpu9250

    mount = (math.pi, 0.0, math.pi / 2)
    rot = Rotation.from_euler("xyz", mount).as_matrix()  # chip -> base_link
    bias_b, offset_b = np.array([0.01, -0.02, 0.03]), np.array([0.2, -0.1, 0.05])
    true_gyro_b, true_accel_b = np.array([0.0, 0.0, 0.3]), np.array([0.0, 0.0, R.GRAVITY_MPS2])
    clock = SimClock()
    bus = FakeMpu9250(ConstantMotion(accel=rot.T @ (true_accel_b + offset_b), gyro=rot.T @ (true_gyro_b + bias_b),
                                     mag=None), clock=clock)
    cal = ImuCalibration(gyro_bias_radps=tuple(bias_b), accel_offset_mps2=tuple(offset_b))
    imu = Mpu9250(Mpu9250.Params(reset_wait_s=0.0, mount_rpy_rad=mount),
                  DriverDeps(clock, smbus=bus, threaded=False, imu_calibration=cal))
    with imu:
        out = []
        for _ in range(3):
            clock.advance(0.01)
            out += imu.read_samples()
    assert out and out[-1].gyro == pytest.approx(true_gyro_b, abs=2e-3)
    assert out[-1].accel == pytest.approx(true_accel_b, abs=0.02)
