"""Paths that do not depend on the current directory or an editable install: bare names resolve
against the bundled configs, maps, scenarios and missions (package data once built), explicit
paths are used as given; and ``robotnav run`` refuses a goal in an obstacle before it starts."""

import os
import subprocess
import sys

import pytest

from robotnav.core import resources
from robotnav.core.errors import UsageError

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_bare_names_resolve_to_bundled_files_and_paths_are_kept(tmp_path):
    assert resources.resolve("config", "sim") == ROOT / "config/sim.yaml"
    assert resources.resolve("map", "lab") == ROOT / "config/maps/lab.yaml"
    assert resources.resolve("scenario", "lab_static") == ROOT / "config/scenarios/lab_static.yaml"
    assert resources.resolve("mission", "lab_patrol") == ROOT / "config/missions/lab_patrol.yaml"
    assert str(resources.resolve("map", "some/dir/lab.yaml")) == "some/dir/lab.yaml"
    with pytest.raises(UsageError, match=r"--map: no bundled map named 'labb' \(known: corridor, corridor_1m, lab, maze"):
        resources.resolve("map", "labb", "--map")


def _cli(*args, cwd, env=None):
    return subprocess.run([sys.executable, "-m", "robotnav", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120, env=env)


def test_commands_work_from_any_directory(tmp_path):
    r = _cli("check-config", "sim", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("# sim: valid"), r.stderr
    r = _cli("plan", "lab", "--start", "1", "1", "--goal", "7", "9", cwd=tmp_path)
    assert r.returncode == 0 and "config/maps/lab.yaml" in r.stdout, r.stderr


def test_a_built_package_carries_the_bundled_files(tmp_path):
    """setup.py's build step, as `pip install .` runs it: the built robotnav finds its maps."""
    lib = tmp_path / "lib"
    r = subprocess.run([sys.executable, "setup.py", "-q", "build_py", "--build-lib", str(lib)], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert (lib / "robotnav/_bundled/maps/lab.pgm").is_file()
    assert (lib / "robotnav/_bundled/systemd/robotnav.service").is_file()
    env = {**os.environ, "PYTHONPATH": str(lib)}
    r = _cli("check-config", "sim", cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stderr
    # the map is found in the built package (refused before anything is compiled for this copy)
    r = _cli("run", "--config", "sim", "--map", "lab", "--goal", "50", "1", cwd=tmp_path, env=env)
    assert r.returncode == 2
    assert f"outside the map {lib}/robotnav/_bundled/maps/lab.yaml" in r.stderr, r.stderr


def test_run_refuses_a_goal_in_an_obstacle_or_a_start_in_a_wall(tmp_path):
    r = _cli("run", "--config", "sim", "--map", "lab", "--goal", "4", "6", "--initial-pose", "1", "1", "0",
             cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [r.stderr.strip()]
    assert "goal 1: goal (4, 6) is inside an inflated obstacle" in r.stderr
    r = _cli("run", "--config", "sim", "--map", "lab", "--goal", "1", "1", "--initial-pose", "4", "6", "0",
             cwd=tmp_path)
    assert r.returncode == 2 and "pose (4, 6) is inside an obstacle" in r.stderr
