"""``robotnav map --teleop``: the robot is driven by hand (robotnav teleop's keys, on a pty) while
it maps; Ctrl-C ends the drive and saves the map, which agrees with the simulated world."""

import json
import pathlib

import pytest
from teleop_pty import Teleop

ROOT = pathlib.Path(__file__).resolve().parents[1]
START_TIMEOUT_S = 180  # imports, numba cache, the drivers opening: on a loaded machine


@pytest.mark.timeout(420)
def test_a_map_driven_by_hand_is_saved_on_quit_and_agrees_with_the_world(tmp_path):
    from robotnav.mapping.metrics import compare_maps
    from robotnav.maps.io import load_map

    out, js = tmp_path / "room", tmp_path / "room.json"
    t = Teleop(["--teleop", "--config", "config/sim.yaml", "--world", "config/maps/lab.yaml",
                "--initial-pose", "1.5", "1.5", "0", "--out", str(out), "--json", str(js)], command=("map",))
    try:
        b0 = t.wait(lambda b: b.get("x") is not None, "the first screen", START_TIMEOUT_S)
        b1 = t.hold("i", lambda b: b["x"] > b0["x"] + 0.6, "0.6 m forward")
        assert abs(b1["y"] - b0["y"]) < 0.05
        # then a look around (a keyframe every 0.35 rad): a cell is free once several beams crossed it
        t.hold("j", lambda b: b["yaw"] > 2.5, "a turn to 2.5 rad")
    finally:
        status = t.close()  # Ctrl-C: the drive is over, the map is saved
    assert status == 0
    report = json.loads(js.read_text())
    assert report["complete"] and report["keyframes"] >= 8
    assert report["truth"]["agreement"] >= 0.95
    built = load_map(tmp_path / "room.yaml")
    assert compare_maps(built, load_map(ROOT / "config" / "maps" / "lab.yaml"))["known_cells"] > 3000
    assert not (tmp_path / "room.partial.yaml").exists()
