"""The calibration tools against the simulator with known errors (``sim.truth``): each must
recover what was injected, and bad input is one line, exit 2 or 1, nothing written."""

from __future__ import annotations

import json
import math

import pytest
import yaml

from robotnav.cli import main
from robotnav.config import imu_calibration, load_config

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
START = ["--map", "lab", "--initial-pose", "1.5", "1.5", "0"]


def sim_config(tmp_path, truth: dict, name: str = "sim.yaml", extra: dict | None = None):
    data = yaml.safe_load((ROOT / "config" / "sim.yaml").read_text())
    data["sim"]["truth"] = truth
    for k, v in (extra or {}).items():
        data[k] = v
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def calibrate(capsys, *args):
    rc = main(["calibrate", *map(str, args)])
    out = capsys.readouterr()
    return rc, out.out, out.err


def error_lines(err: str) -> list[str]:
    """What the CLI says about a failure (the lifecycle's log lines aside)."""
    return [ln for ln in err.splitlines() if ln.startswith("robotnav:")]


@pytest.mark.parametrize("scale", [1.03, 0.97])
def test_odometry_recovers_the_wheel_radius_and_the_lever(tmp_path, capsys, scale):
    truth = {"wheel_radius_m": 0.0485 * scale, "lx_m": 0.095 * (2 - scale), "ly_m": 0.105 * (2 - scale)}
    cfg = sim_config(tmp_path, truth)
    rc, out, err = calibrate(capsys, "odometry", "--config", cfg, *START, "--radius-m", "0.6", "--repeats", "2",
                             "--json", tmp_path / "od.json", "--out", tmp_path / "cal.yaml")
    assert rc == 0, err
    est = json.loads((tmp_path / "od.json").read_text())
    assert est["wheel_radius_m"] == pytest.approx(truth["wheel_radius_m"], rel=0.005), out
    assert est["lever_m"] == pytest.approx(truth["lx_m"] + truth["ly_m"], rel=0.01), out
    assert 0 < est["wheel_radius_m_std"] < 0.005 * truth["wheel_radius_m"]
    assert est["lever_m_std"] > 0 and est["strafe_slip_std"] > 0 and abs(est["strafe_slip"]) < 0.05
    assert est["measured"]["map"].endswith("lab.yaml") and est["measured"]["at"]
    # the config that loads the file believes the measured geometry
    with_cal = sim_config(tmp_path, truth, "with.yaml", {"calibration": {"file": str(tmp_path / "cal.yaml")}})
    g = load_config(with_cal).geometry
    assert g.wheel_radius_m == pytest.approx(est["wheel_radius_m"], rel=1e-6)
    assert g.lx_m + g.ly_m == pytest.approx(est["lever_m"], rel=1e-6)
    assert g.lx_m / g.ly_m == pytest.approx(0.095 / 0.105)


def test_lidar_recovers_the_mount(tmp_path, capsys):
    truth = {"lidar_mount_x_m": 0.04, "lidar_mount_y_m": -0.025, "lidar_mount_yaw_rad": math.radians(2.0)}
    cfg = sim_config(tmp_path, truth)
    rc, out, err = calibrate(capsys, "lidar", "--config", cfg, *START, "--radius-m", "0.4", "--repeats", "1",
                             "--stops", "6", "--json", tmp_path / "li.json", "--out", tmp_path / "cal.yaml")
    assert rc == 0, err
    est = json.loads((tmp_path / "li.json").read_text())
    assert est["mount_yaw_rad"] == pytest.approx(truth["lidar_mount_yaw_rad"], abs=math.radians(0.3)), out
    assert est["mount_x_m"] == pytest.approx(truth["lidar_mount_x_m"], abs=0.01), out
    assert est["mount_y_m"] == pytest.approx(truth["lidar_mount_y_m"], abs=0.01), out
    assert all(est[k + "_std"] > 0 for k in ("mount_x_m", "mount_y_m", "mount_yaw_rad"))
    with_cal = sim_config(tmp_path, truth, "with.yaml", {"calibration": {"file": str(tmp_path / "cal.yaml")}})
    lp = load_config(with_cal).drivers.lidar.params
    assert (lp.mount_x_m, lp.mount_y_m, lp.mount_yaw_rad) == pytest.approx(
        (est["mount_x_m"], est["mount_y_m"], est["mount_yaw_rad"]), abs=1e-6)


def test_imu_recovers_gyro_bias_and_hard_iron(tmp_path, capsys):
    truth = {"gyro_bias_radps": [0.011, -0.007, 0.013], "accel_bias_mps2": [0.12, -0.2, 0.05],
             "mag_hard_iron_uT": [15.0, -9.0, 4.0],
             "mag_soft_iron": [[1.1, 0.05, 0.0], [0.05, 0.9, 0.0], [0.0, 0.0, 1.0]]}
    cfg = sim_config(tmp_path, truth)
    rc, out, err = calibrate(capsys, "imu", "--config", cfg, "--still-s", "4", "--pose-s", "1.5",
                             "--json", tmp_path / "imu.json", "--out", tmp_path / "cal.yaml")
    assert rc == 0, err
    est = json.loads((tmp_path / "imu.json").read_text())
    for got, want in zip(est["gyro_bias_radps"], truth["gyro_bias_radps"], strict=True):
        assert got == pytest.approx(want, abs=0.002), out
    for got, want in zip(est["accel_bias_mps2"], truth["accel_bias_mps2"], strict=True):
        assert got == pytest.approx(want, abs=0.02), out
    hard = truth["mag_hard_iron_uT"]
    err_xy = math.hypot(est["mag_hard_iron_uT"][0] - hard[0], est["mag_hard_iron_uT"][1] - hard[1])
    assert err_xy < 0.05 * math.hypot(*hard), out
    assert est["mag_hard_iron_uT"][2] is None and est["mag_hard_iron_uT_std"][2] is None  # not observable
    # the soft-iron block undoes the distortion (up to scale): W S is a multiple of the identity
    W = [row[:2] for row in est["mag_soft_iron"][:2]]
    S = [row[:2] for row in truth["mag_soft_iron"][:2]]
    WS = [[sum(W[i][k] * S[k][j] for k in range(2)) for j in range(2)] for i in range(2)]
    assert WS[0][1] == pytest.approx(0, abs=0.02) and WS[1][0] == pytest.approx(0, abs=0.02)
    assert WS[0][0] == pytest.approx(WS[1][1], rel=0.02)
    assert any("accel_scale" in u for u in est["unobservable"])
    # a config loading the file hands the IMU driver the correction
    with_cal = sim_config(tmp_path, truth, "with.yaml", {"calibration": {"file": str(tmp_path / "cal.yaml")}})
    c = load_config(with_cal)
    cal = imu_calibration(c)
    assert cal is not None and cal.gyro_bias_radps == pytest.approx(est["gyro_bias_radps"])
    assert c.localization.magnetometer.calibrated


def test_no_map_is_one_line_exit_2_and_nothing_written(tmp_path, capsys):
    cfg = sim_config(tmp_path, {})
    rc, out, err = calibrate(capsys, "lidar", "--config", cfg, "--out", tmp_path / "cal.yaml",
                             "--json", tmp_path / "x.json")
    assert rc == 2 and len(error_lines(err)) == 1 and "--map" in error_lines(err)[0]
    assert not (tmp_path / "cal.yaml").exists() and not (tmp_path / "x.json").exists()


def test_an_obstacle_within_the_radius_is_refused_before_moving(tmp_path, capsys):
    cfg = sim_config(tmp_path, {})
    # (1.0, 1.0) is 0.95 m from the nearest wall: too close for a radius of 1 m
    rc, out, err = calibrate(capsys, "odometry", "--config", cfg, "--map", "lab", "--initial-pose", "1", "1", "0",
                             "--radius-m", "1.0", "--out", tmp_path / "cal.yaml")
    assert rc == 1 and len(error_lines(err)) == 1, err
    assert "obstacle" in error_lines(err)[0] and "--radius-m" in error_lines(err)[0]
    assert not (tmp_path / "cal.yaml").exists()


def test_a_scan_match_that_does_not_converge_is_exit_1(tmp_path, capsys):
    # the lidar really points 80 degrees away from where the config says: nothing matches the map
    cfg = sim_config(tmp_path, {"lidar_mount_yaw_rad": math.radians(80)})
    rc, out, err = calibrate(capsys, "lidar", "--config", cfg, *START, "--json", tmp_path / "x.json")
    assert rc == 1 and len(error_lines(err)) == 1 and "scan matching" in error_lines(err)[0], err
    assert not (tmp_path / "x.json").exists()


def test_a_magnetometer_fit_that_does_not_converge_is_exit_1(tmp_path, capsys):
    data = yaml.safe_load((ROOT / "config" / "sim.yaml").read_text())
    data["drivers"]["imu"] = {"backend": "sim", "mag_field_t": [0.0, 0.0, 0.0]}  # no field to fit
    cfg = tmp_path / "nofield.yaml"
    cfg.write_text(yaml.safe_dump(data))
    rc, out, err = calibrate(capsys, "imu", "--config", cfg, "--still-s", "2", "--pose-s", "0.5",
                             "--out", tmp_path / "cal.yaml")
    assert rc == 1 and len(error_lines(err)) == 1 and "magnetometer" in error_lines(err)[0], err
    assert not (tmp_path / "cal.yaml").exists()


def test_odometry_without_a_map_uses_the_distance_the_user_measured(tmp_path, capsys, monkeypatch):
    from robotnav.runtime import calibration_tools

    k = 1.02  # the wheels are 2 % larger: the robot really goes 2 % farther than its encoders say
    cfg = sim_config(tmp_path, {"wheel_radius_m": 0.0485 * k}, extra={})
    data = yaml.safe_load(cfg.read_text())
    data["sim"]["wheel_slip_std"] = 0.0  # the user's tape measure sees exactly the wheels' travel
    cfg.write_text(yaml.safe_dump(data))
    asked = []
    monkeypatch.setattr(calibration_tools, "_ask_distance", lambda enc_m: asked.append(enc_m) or enc_m * k)
    monkeypatch.setattr("sys.stdin.isatty", lambda: True, raising=False)
    rc, out, err = calibrate(capsys, "odometry", "--config", cfg, "--radius-m", "0.4", "--json", tmp_path / "od.json")
    assert rc == 0, err
    est = json.loads((tmp_path / "od.json").read_text())
    assert asked and asked[0] == pytest.approx(0.4, abs=0.02)
    assert est["wheel_radius_m"] == pytest.approx(0.0485 * k, rel=0.001)
    assert est["lever_m"] is None and est["measured"]["map"] is None
