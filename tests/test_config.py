"""Every kind of broken config gets one line naming file, key and expectation, and exit status 2."""

import subprocess
import sys

import pytest
import yaml

from robotnav.cli import main
from robotnav.config import load_config
from robotnav.core.errors import ConfigError


@pytest.fixture
def good(repo_root):
    return yaml.safe_load((repo_root / "tests/data/mock.yaml").read_text())


def write(tmp_path, data, name="robot.yaml"):
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return p


def test_good_config_loads_typed(repo_root):
    cfg = load_config(repo_root / "tests/data/mock.yaml")
    assert cfg.limits.max_vx_mps == 0.5
    assert cfg.drivers.lidar.backend == "mock" and cfg.drivers.lidar.params.beams == 180
    assert cfg.planner.l_min_m == 0.1  # defaults for sections not given


@pytest.mark.parametrize("mutate, key, expected", [
    (lambda d: d["limits"].update(max_vx_mps=-0.5), "limits.max_vx_mps", "expected a number > 0 and <= 5, got -0.5"),
    (lambda d: d["limits"].update(max_vxx_mps=0.5), "limits.max_vxx_mps", "expected a known key"),
    (lambda d: d["geometry"].pop("wheel_radius_m"), "geometry.wheel_radius_m", "missing key"),
    (lambda d: d["geometry"].update(encoder_counts_per_rev="many"), "geometry.encoder_counts_per_rev", "expected a whole number >= 1 and <= 1048576, got 'many'"),
    (lambda d: d.update(drive="tank"), "drive", "expected one of mecanum, differential, got 'tank'"),
    (lambda d: d["drivers"]["lidar"].update(backend="velodyne"), "drivers.lidar.backend", "expected one of mock, rplidar, sim, got 'velodyne'"),
    (lambda d: d["drivers"]["lidar"].update(beams=2), "drivers.lidar.beams", "expected a whole number >= 8 and <= 8192, got 2"),
    (lambda d: d.update(dwa={"sim_time_s": 0.5, "sim_dt_s": 0.8}), "dwa.sim_dt_s", "expected a number <= sim_time_s"),
    (lambda d: d.update(dwa={"alpha_head": -1}), "dwa.alpha_head", "expected a number >= 0 and <= 1000, got -1"),
    (lambda d: d.update(dwa={"samples_vx": 0}), "dwa.samples_vx", "expected a whole number >= 1 and <= 101, got 0"),
    (lambda d: d["limits"].update(max_ax_mps2=True), "limits.max_ax_mps2", "expected a number > 0 and <= 20, got True"),
    (lambda d: d.pop("drivers"), "drivers", "missing key"),
])
def test_each_broken_key_gets_one_line(tmp_path, good, mutate, key, expected):
    mutate(good)
    p = write(tmp_path, good)
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(f"{p}: {key}: "), msg
    assert expected in msg, msg


@pytest.mark.parametrize("text, expected", [
    ("", "expected a YAML mapping, got an empty file"),
    ("drive: [mecanum\n", "expected valid YAML"),
    ("- a\n- b\n", "expected a YAML mapping at the top level"),
])
def test_malformed_and_empty_files(tmp_path, text, expected):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert expected in str(ei.value) and str(p) in str(ei.value)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "nope.yaml")


def test_cli_check_config_ok(repo_root, capsys):
    assert main(["check-config", str(repo_root / "tests/data/mock.yaml")]) == 0
    out = capsys.readouterr().out
    assert "valid" in out and "max_vx_mps: 0.5" in out


def test_cli_bad_config_exit_2_one_line_no_traceback(tmp_path, good):
    good["limits"]["max_vx_mps"] = -0.5
    p = write(tmp_path, good)
    r = subprocess.run([sys.executable, "-m", "robotnav", "check-config", str(p)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"robotnav: {p}: limits.max_vx_mps: expected a number > 0 and <= 5, got -0.5"]
    assert "Traceback" not in r.stderr


def test_cli_version_and_help():
    r = subprocess.run([sys.executable, "-m", "robotnav", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("robotnav ")
    r = subprocess.run([sys.executable, "-m", "robotnav", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "check-config" in r.stdout
