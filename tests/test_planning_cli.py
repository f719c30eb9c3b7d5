"""``robotnav plan``: output, JSON, plot, and one-line errors with the right exit status."""

import json
import subprocess
import sys

import numpy as np
import pytest

from robotnav.cli import main
from robotnav.maps.bundled import bundled_map_path
from robotnav.maps.io import write_pgm

LAB = str(bundled_map_path("lab"))


def run(capsys, *argv):
    code = main(["plan", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(err):
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("robotnav: ") and "Traceback" not in err
    return lines[0]


def test_plan_prints_metrics_and_writes_json(capsys, tmp_path):
    out_json = tmp_path / "p.json"
    code, out, err = run(capsys, LAB, "--start", "1", "1", "--goal", "7", "9", "--repeat", "3",
                         "--json", str(out_json))
    assert code == 0, err
    assert "turning_points" in out and "median of 3 runs" in out
    data = json.loads(out_json.read_text())
    for key in ("path", "key_points", "length_m", "turning_points", "total_turn_rad",
                "max_curvature_inv_m", "min_clearance_m", "path_nodes", "expanded_nodes", "plan_time_ms"):
        assert key in data
    path = np.array(data["path"])
    assert path[0] == pytest.approx([1, 1]) and path[-1] == pytest.approx([7, 9])
    assert data["min_clearance_m"] >= 0.23  # footprint 0.18 + margin 0.05 from config/sim.yaml
    assert data["smoothed"] is True and data["planner"] == "improved"


def test_planner_choice_no_smooth_and_inflate(capsys, tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert run(capsys, LAB, "--start", "1", "1", "--goal", "7", "9", "--planner", "astar", "--json", str(a))[0] == 0
    assert run(capsys, LAB, "--start", "1", "1", "--goal", "7", "9", "--no-smooth", "--inflate", "0.4",
               "--json", str(b))[0] == 0
    da, db = json.loads(a.read_text()), json.loads(b.read_text())
    assert da["planner"] == "astar" and db["smoothed"] is False
    assert db["inflation_radius_m"] == 0.4 and db["min_clearance_m"] >= 0.4
    assert db["turning_points"] < da["turning_points"]


def test_plot_writes_a_png(capsys, tmp_path):
    png = tmp_path / "plan.png"
    code, _, err = run(capsys, LAB, "--start", "1", "1", "--goal", "7", "9", "--plot", str(png))
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("argv, status, text", [
    (("--start", "-1", "1", "--goal", "7", "9"), 2, "outside the map"),
    (("--start", "1", "1", "--goal", "7", "12"), 2, "goal (7, 12) is outside the map"),
    (("--start", "1.6", "3.4", "--goal", "7", "9"), 2, "start (1.6, 3.4) is inside an inflated obstacle"),
    (("--start", "1", "1", "--goal", "7.85", "9"), 2, "goal (7.85, 9) is inside an inflated obstacle"),
    (("--start", "1", "1", "--goal", "7", "9", "--inflate", "-1"), 2, "--inflate"),
    (("--start", "1", "1", "--goal", "7", "9", "--repeat", "0"), 2, "--repeat"),
])
def test_bad_start_goal_and_arguments(capsys, argv, status, text):
    code, _, err = run(capsys, LAB, *argv)
    assert code == status
    assert text in one_line_error(err)


def test_no_path_is_exit_1(capsys, tmp_path):
    img = np.full((40, 60), 254, np.uint8)
    img[:, 30] = 0  # a wall splitting the map
    write_pgm(tmp_path / "split.pgm", img)
    (tmp_path / "split.yaml").write_text("image: split.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"
                                         "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    code, _, err = run(capsys, str(tmp_path / "split.yaml"), "--start", "0.5", "1", "--goal", "2.5", "1")
    assert code == 1
    assert one_line_error(err).startswith("robotnav: no path from (0.5, 1) to (2.5, 1)")


def _map_files(tmp_path, yaml_text, pgm_bytes=None):
    if pgm_bytes is not None:
        (tmp_path / "m.pgm").write_bytes(pgm_bytes)
    (tmp_path / "m.yaml").write_text(yaml_text)
    return str(tmp_path / "m.yaml")


GOOD_YAML = "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"


@pytest.mark.parametrize("case, text", [
    ("missing", "no such map file"),
    ("malformed_yaml", "malformed YAML"),
    ("truncated", "truncated PGM"),
    ("not_pgm", "not a PGM image"),
    ("missing_image", "cannot read image"),
    ("resolution", "resolution: expected a number in [0.005, 1.0]"),
])
def test_bad_map_files(capsys, tmp_path, case, text):
    pgm = b"P5\n60 40\n255\n" + bytes([254]) * 2400
    if case == "missing":
        path = str(tmp_path / "nope.yaml")
    elif case == "malformed_yaml":
        path = _map_files(tmp_path, "image: [m.pgm\nresolution: 0.05", pgm)
    elif case == "truncated":
        path = _map_files(tmp_path, GOOD_YAML, pgm[:1000])
    elif case == "not_pgm":  # the YAML names an image that is not a PGM
        path = _map_files(tmp_path, GOOD_YAML, b"\x89PNG\r\n\x1a\n" + bytes(100))
    elif case == "missing_image":
        path = _map_files(tmp_path, GOOD_YAML.replace("m.pgm", "other.pgm"), pgm)
    else:
        path = _map_files(tmp_path, GOOD_YAML.replace("0.05", "0"), pgm)
    code, _, err = run(capsys, path, "--start", "1", "1", "--goal", "2", "1")
    assert code == 2
    line = one_line_error(err)
    named = {"missing": "nope.yaml", "malformed_yaml": "m.yaml", "truncated": "m.pgm",
             "not_pgm": "m.pgm", "missing_image": "other.pgm", "resolution": "m.yaml"}[case]
    assert text in line and f"{named}: " in line  # names the file at fault


def test_planners_do_not_import_matplotlib():
    code = ("import sys; import robotnav.planning.astar, robotnav.planning.improved; "
            "from robotnav.planning import make_planner; "
            "assert 'matplotlib' not in sys.modules, 'matplotlib imported'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_plan_json_reports_the_search_steps_and_the_fallback(capsys, tmp_path):
    out_json = tmp_path / "p.json"
    code, out, err = run(capsys, LAB, "--start", "1", "1", "--goal", "7", "9", "--json", str(out_json))
    assert code == 0, err
    data = json.loads(out_json.read_text())
    steps, raw = np.array(data["step_lengths_m"]), np.array(data["raw_path"])
    assert data["fallback_used"] is False
    # the search's steps before key-point removal: the legs of raw_path, not of the key points
    assert len(steps) == len(raw) - 1 > len(data["key_points"])
    assert steps == pytest.approx(np.hypot(*np.diff(raw, axis=0).T))
    assert np.mean((steps >= 0.1 - 1e-9) & (steps <= 0.2 + 1e-9)) >= 0.9  # eq. 4's bounds
    assert "steps_in_bounds" in out


def test_plan_json_says_when_the_grid_fallback_ran(capsys, tmp_path):
    # a gap whose free band is a sliver: the adaptive search misses it, the grid A* does not
    occ = np.zeros((60, 120), dtype=bool)
    occ[30:33, :] = True
    occ[30:33, 56:64] = False
    pgm = tmp_path / "m.pgm"
    write_pgm(pgm, np.where(occ, 0, 254).astype(np.uint8))
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n"
                                     "occupied_thresh: 0.65\nfree_thresh: 0.196\nnegate: 0\n")
    out_json = tmp_path / "p.json"
    code, out, err = run(capsys, str(tmp_path / "m.yaml"), "--start", "3", "0.5", "--goal", "3", "2.5",
                         "--inflate", "0.199", "--json", str(out_json))
    assert code == 0, err
    data = json.loads(out_json.read_text())
    assert data["fallback_used"] is True and "fallback" in out
    assert np.array(data["step_lengths_m"]).max() < 0.1  # the grid A*'s one-cell steps
