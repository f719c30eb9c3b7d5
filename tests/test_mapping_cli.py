"""``robotnav map`` in the simulator: a map built from the robot's lidar is navigated by
``robotnav sim``; bad input is one line and an exit code; a partial map is never the map."""

from __future__ import annotations

import json
import pathlib

import pytest

from robotnav.cli import main
from robotnav.maps.io import load_map

ROOT = pathlib.Path(__file__).resolve().parents[1]
LAB = ROOT / "config/maps/lab.yaml"

MISSION = """map: {lab}
initial_pose: [1.0, 1.0, 0.0]
waypoints:
  - [3.0, 1.0]
  - [3.0, 2.5]
  - [1.0, 1.0, 0.0]
"""


def _mission(tmp_path) -> str:
    p = tmp_path / "mission.yaml"
    p.write_text(MISSION.format(lab=LAB))
    return str(p)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("map")
    out = tmp / "built"
    rc = main(["map", "--config", str(ROOT / "config/sim.yaml"), "--world", str(LAB),
               "--mission", _mission(tmp), "--out", str(out), "--json", str(tmp / "built.json"),
               "--time-limit", "120"])
    return rc, tmp, json.loads((tmp / "built.json").read_text())


def test_map_is_written_and_reports_what_it_mapped(built):
    rc, tmp, report = built
    assert rc == 0
    assert report["complete"] and report["keyframes"] > 5 and report["area_m2"] > 10
    assert report["truth"]["agreement"] >= 0.95
    grid = load_map(tmp / "built.yaml")
    assert grid.occupied.any() and (~grid.unknown & ~grid.occupied).any()
    assert not (tmp / "built.partial.yaml").exists()


def test_the_built_map_is_navigated_by_robotnav_sim(built, capsys):
    _, tmp, _ = built
    scenario = tmp / "on_built.yaml"
    scenario.write_text("map: built.yaml\nstart: [1.0, 1.0, 0.0]\ngoal: [3.0, 2.0]\ntime_limit_s: 60\n")
    rc = main(["sim", str(scenario), "--config", str(ROOT / "config/sim.yaml"), "--json", str(tmp / "sim.json")])
    result = json.loads((tmp / "sim.json").read_text())
    assert rc == 0 and result["reached"] and result["collisions"] == 0


def test_an_unwritable_output_is_one_line_and_exit_2(tmp_path, capsys):
    rc = main(["map", "--world", str(LAB), "--mission", _mission(tmp_path),
               "--out", str(tmp_path / "no" / "such" / "dir" / "m")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--out" in err[0]


def test_without_a_mission_or_a_world_it_says_so(tmp_path, capsys):
    assert main(["map", "--world", str(LAB), "--out", str(tmp_path / "m")]) == 2
    assert "--mission" in capsys.readouterr().err
    assert main(["map", "--mission", _mission(tmp_path), "--out", str(tmp_path / "m")]) == 2
    assert "--world" in capsys.readouterr().err


def test_no_lidar_data_writes_nothing_and_exits_1(tmp_path, capsys):
    # stopped before the first revolution of the lidar (10 Hz) completes
    rc = main(["map", "--world", str(LAB), "--mission", _mission(tmp_path), "--out", str(tmp_path / "m"),
               "--time-limit", "0.05"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and "no lidar data" in err[0]
    assert not (tmp_path / "m.yaml").exists() and not (tmp_path / "m.partial.yaml").exists()


def test_an_unfinished_mission_writes_only_a_partial_map(tmp_path, capsys):
    rc = main(["map", "--world", str(LAB), "--mission", _mission(tmp_path), "--out", str(tmp_path / "m"),
               "--time-limit", "3"])
    assert rc == 1
    assert (tmp_path / "m.partial.yaml").exists() and not (tmp_path / "m.yaml").exists()
    assert "partial" in capsys.readouterr().err
