"""The systemd unit and udev rules: hardened (systemd-analyze's exposure score <= 3.5 when the tool
is there), Type=notify with a watchdog, numba's cache in the CacheDirectory, and
``robotnav install-service`` writing them for this installation."""

import re
import shutil
import subprocess
import sys

import pytest

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
UNIT = ROOT / "config/systemd/robotnav.service"


def _directives(text):
    out = {}
    for line in text.splitlines():
        if "=" in line and not line.lstrip().startswith(("#", "[")):
            k, _, v = line.partition("=")
            out.setdefault(k.strip(), []).append(v.strip())
    return out


def _exposure(path):
    r = subprocess.run(["systemd-analyze", "security", "--offline=true", str(path)], capture_output=True,
                       text=True, timeout=60)
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d)", r.stdout + r.stderr)
    assert m, r.stdout + r.stderr
    return float(m.group(1))


def test_unit_is_a_notify_service_with_a_watchdog_and_its_directories():
    d = _directives(UNIT.read_text())
    assert d["Type"] == ["notify"] and float(d["WatchdogSec"][0]) >= 2  # a few 1-s ping periods
    assert d["KillMode"] == ["mixed"] and d["RestartPreventExitStatus"] == ["2"]
    assert "serve" in d["ExecStart"][0]
    for k in ("RuntimeDirectory", "StateDirectory", "CacheDirectory"):
        assert d[k] == ["robotnav"]
    assert "NUMBA_CACHE_DIR=/var/cache/robotnav/numba" in d["Environment"]
    assert d["UMask"] == ["0027"] and d["DevicePolicy"] == ["closed"] and d["NoNewPrivileges"] == ["yes"]
    assert d["RestrictAddressFamilies"] == ["AF_UNIX AF_CAN AF_NETLINK"] and d["CapabilityBoundingSet"] == [""]
    assert "MemoryDenyWriteExecute" not in d  # numba writes executable code


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
def test_unit_exposure_score_is_at_most_3_5():
    assert _exposure(UNIT) <= 3.5


def test_udev_rules_name_the_devices_robot_yaml_uses():
    rules = (ROOT / "config/udev/99-robotnav.rules").read_text()
    assert 'SYMLINK+="rplidar"' in rules and 'SYMLINK+="robotnav-mcu"' in rules and 'NAME="can0"' in rules
    robot = (ROOT / "config/robot.yaml").read_text()
    assert "port: /dev/rplidar" in robot and "port: /dev/robotnav-mcu" in robot


def _install(*args):
    return subprocess.run([sys.executable, "-m", "robotnav", "install-service", *args], capture_output=True,
                          text=True, timeout=120, cwd=ROOT)


def test_install_service_dry_run_writes_nothing_and_a_real_run_writes_the_files(tmp_path):
    r = _install("--prefix", str(tmp_path), "--user", "rover", "--dry-run")
    assert r.returncode == 0, r.stderr
    assert "would write" in r.stdout and "User=rover" in r.stdout and "useradd" in r.stdout
    assert not any(tmp_path.iterdir())
    r = _install("--prefix", str(tmp_path), "--user", "rover")
    assert r.returncode == 0, r.stderr
    unit = (tmp_path / "etc/systemd/system/robotnav.service").read_text()
    d = _directives(unit)
    assert d["User"] == ["rover"] and d["Group"] == ["rover"]
    assert d["ExecStart"][0].endswith("serve --config /etc/robotnav/robot.yaml")
    exe = d["ExecStart"][0].split()[0]
    assert exe.endswith("robotnav") or exe == sys.executable
    assert (tmp_path / "etc/udev/rules.d/99-robotnav.rules").read_text() == (
        ROOT / "config/udev/99-robotnav.rules").read_text()
    cfg = tmp_path / "etc/robotnav/robot.yaml"
    cfg.write_text(cfg.read_text() + "# edited\n")
    r = _install("--prefix", str(tmp_path))
    assert r.returncode == 0 and "kept" in r.stdout and cfg.read_text().endswith("# edited\n")
    if shutil.which("systemd-analyze"):
        assert _exposure(tmp_path / "etc/systemd/system/robotnav.service") <= 3.5
    r = _install("--prefix", str(tmp_path), "--user", "Bad User")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "--user" in r.stderr
