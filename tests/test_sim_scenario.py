"""Scenario files: the bundled ones load; bad ones are one-line errors naming file and key."""

import pathlib

import pytest

from robotnav.cli import main
from robotnav.core.errors import ConfigError
from robotnav.sim.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCEN = ROOT / "config" / "scenarios"
BUNDLED = ("lab_static", "lab_dynamic", "paper_trap", "corridor_crossing", "corridor_oncoming", "unmapped_box")


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_scenarios_load_and_their_obstacles_stay_off_the_walls(name):
    s = load_scenario(SCEN / f"{name}.yaml", 0.18)
    assert s.name == name and s.time_limit_s > 0
    for o in s.obstacles:  # a person walking through a wall would be a broken scenario
        for t in [i * 0.25 for i in range(int(s.time_limit_s * 4))]:
            x, y = o.position(t)
            clear = float(s.map.distance.distance_at((x, y))) - 0.5 * s.map.resolution
            assert clear >= o.extent_m - 1e-6, f"{o.name} in a wall at t={t}"


def test_unmapped_box_is_in_the_world_not_the_map():
    s = load_scenario(SCEN / "unmapped_box.yaml", 0.18)
    (box,) = s.static_additions
    cx, cy = box.position(0.0)
    assert bool(s.map.is_free((cx, cy)))


def _write(tmp_path, text):
    p = tmp_path / "bad.yaml"
    p.write_text(f"map: {ROOT / 'config/maps/lab.yaml'}\n" + text)
    return p


@pytest.mark.parametrize("text, key, words", [
    ("start: [1.0, 1.0, 0.0]\ngoal: [7.0, 9.0]\ntime_limit_s: 10\nspeed: 3\n", "speed", "known key"),
    ("start: [1.0, 1.0, 0.0]\ngoal: [7.0, 9.0]\n", "time_limit_s", "missing"),
    ("start: [1.6, 3.4, 0.0]\ngoal: [7.0, 9.0]\ntime_limit_s: 10\n", "start", "footprint is free"),
    ("start: [1.0, 1.0, 0.0]\ngoal: [4.2, 6.05]\ntime_limit_s: 10\n", "goal", "footprint is free"),
    ("start: [1.0, 1.0, 0.0]\ngoal: [70.0, 9.0]\ntime_limit_s: 10\n", "goal", "inside the map"),
    ("start: [1.0, 1.0]\ngoal: [7.0, 9.0]\ntime_limit_s: 10\n", "start", "list of 3"),
    ("start: [1.0, 1.0, 0.0]\ngoal: [7.0, 9.0]\ntime_limit_s: 10\n"
     "static_additions:\n  - {shape: box, center: [5.0, 5.0]}\n", "static_additions[0].size_m", "box"),
    ("start: [1.0, 1.0, 0.0]\ngoal: [7.0, 9.0]\ntime_limit_s: 10\n"
     "obstacles:\n  - {shape: circle, radius_m: 0.2, path: [[3, 1], [3, 5]], speed_mps: 1, mode: zigzag}\n",
     "obstacles[0].mode", "pingpong"),
    ("start: [1.0, 1.0, 0.0]\ngoal: [7.0, 9.0]\ntime_limit_s: 10\n"
     "obstacles:\n  - {shape: circle, radius_m: 0.3, path: [[1.2, 1.2]], speed_mps: 0}\n", "start", "obstacle 0"),
])
def test_bad_scenarios_are_one_line_errors(tmp_path, text, key, words):
    p = _write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        load_scenario(p, 0.18)
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith(str(p)) and ei.value.key == key and words in msg


def test_missing_map_and_the_cli_exit_status(tmp_path, capsys):
    p = tmp_path / "s.yaml"
    p.write_text("map: nowhere.yaml\nstart: [1, 1, 0]\ngoal: [2, 2]\ntime_limit_s: 5\n")
    with pytest.raises(ConfigError, match="map: expected an existing map file"):
        load_scenario(p, 0.18)
    assert main(["sim", str(p), "--config", str(ROOT / "config/sim.yaml")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("robotnav: ") and "map" in err[0]
