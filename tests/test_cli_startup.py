"""Start-up cost of the command line: which modules a command pulls in (not how long it takes).

Each case runs in a fresh interpreter, so the modules imported are exactly the command's own.
"""

from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

_PROBE = r"""
import contextlib, io, json, sys
from robotnav.cli import main
out = io.StringIO()
with contextlib.redirect_stdout(out):
    try:
        rc = main(sys.argv[1:])
    except SystemExit as e:
        rc = e.code
print(json.dumps({"rc": rc, "out": out.getvalue(), "modules": sorted(sys.modules)}))
"""


def _modules(*argv: str) -> tuple[object, str, set[str]]:
    proc = subprocess.run([sys.executable, "-c", _PROBE, *argv], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, check=True)
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    return data["rc"], data["out"], {m.split(".")[0] for m in data["modules"]}


HEAVY = {"numpy", "scipy", "numba", "filterpy", "cantools", "can", "serial", "rplidar", "matplotlib"}


@pytest.mark.parametrize("argv", [["--version"], ["--help"], ["probe", "--help"]])
def test_version_and_help_import_no_numeric_or_hardware_library(argv):
    rc, out, mods = _modules(*argv)
    assert rc == 0
    assert out.startswith("robotnav 0.") if argv == ["--version"] else "usage: robotnav" in out
    assert not (mods & HEAVY), f"{argv} imported {sorted(mods & HEAVY)}"
    assert "drivers" not in mods


def test_help_lists_every_command_and_probe_family():
    _, out, _ = _modules("--help")
    for name in ("check-config", "plan", "sim", "run", "bench", "probe"):
        assert name in out
    _, out, _ = _modules("probe", "--help")
    for family in ("lidar", "imu", "motors"):
        assert family in out


def test_probe_family_options_are_there_when_that_family_is_parsed():
    rc, out, mods = _modules("probe", "imu", "--help")
    assert rc == 0 and "--fake" in out and "--bus" in out
    assert "drivers" in mods


def test_check_config_loads_no_compiled_kernels_and_no_scipy():
    rc, out, mods = _modules("check-config", str(ROOT / "config" / "robot.yaml"))
    assert rc == 0 and "valid" in out
    assert not (mods & {"numba", "scipy", "filterpy", "cantools"}), sorted(mods & {"numba", "scipy", "filterpy", "cantools"})


_FULL_PROBE = r"""
import json, sys
from robotnav.cli import main
rc = main(sys.argv[1:])
print(json.dumps({"rc": rc, "modules": sorted(sys.modules)}))
"""


def test_the_robots_start_path_imports_neither_scipy_signal_nor_scipy_stats():
    """``scipy.signal`` is slow to import (its docstrings are parsed at import: ~0.4 s at load 16);
    the path metrics and the localisation streams import it only when they smooth or filter.
    ``scipy.stats`` comes with ``filterpy.kalman``'s package (~0.75 s and ~45 MB on a quiet
    machine): the EKF and the tracker do their own steps (compiled kernels)."""
    proc = subprocess.run([sys.executable, "-c", _FULL_PROBE, "--log-level", "warning", "run", "--config", "sim",
                           "--mission", "lab_patrol", "--max-cycles", "1", "--no-blackbox"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120, check=True)
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    assert data["rc"] == 0
    assert "robotnav.planning.metrics" in data["modules"]  # the planners' metrics are there...
    assert "scipy.signal" not in data["modules"]  # ...without scipy.signal
    assert "robotnav.perception.tracking" in data["modules"] and "robotnav.localization.ekf" in data["modules"]
    assert not {"scipy.stats", "filterpy.kalman"} & set(data["modules"])
