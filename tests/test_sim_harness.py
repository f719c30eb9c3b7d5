"""The mission harness: the interim stack reaches a goal; runs are deterministic; the CLI."""

import json
import pathlib

import pytest

from robotnav.cli import main
from robotnav.config import load_config
from robotnav.sim.harness import WALL_CLOCK_KEYS, Mission, interim_stack_factory
from robotnav.sim.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
CFG = ROOT / "config" / "sim.yaml"
KEYS = {"reached", "time_s", "path_length_m", "turning_points", "collisions", "min_clearance_m",
        "end_error_m", "wall_s"}


def _scenario(tmp_path, extra="", goal="[3.5, 1.6]", limit=20):
    p = tmp_path / "short.yaml"
    p.write_text(f"map: {ROOT / 'config/maps/lab.yaml'}\nstart: [1.0, 1.0, 0.0]\ngoal: {goal}\n"
                 f"time_limit_s: {limit}\nseed: 4\n{extra}")
    return p


CROSSER = ("obstacles:\n  - {shape: circle, radius_m: 0.25, path: [[2.3, 0.4], [2.3, 2.6]], "
           "speed_mps: 0.8, mode: pingpong}\n")


def _run(path, seed=None):
    cfg = load_config(CFG)
    m = Mission(cfg, load_scenario(path, cfg.geometry.footprint_radius_m), seed=seed)
    return m, m.run(interim_stack_factory)


def test_interim_stack_drives_a_short_scenario_to_the_goal(tmp_path):
    m, r = _run(_scenario(tmp_path))
    assert r["reached"] and r["stack_finished"] and r["collisions"] == 0
    assert r["end_error_m"] < 0.15 and r["time_s"] < 20
    assert r["path_length_m"] == pytest.approx(2.58, abs=0.15)  # about the straight line
    assert r["min_clearance_m"] > 0.3
    tr = m.recorder.trace()
    assert tr["true_pose"].shape == (r["control_cycles"], 3) and tr["est_pose"].shape[1] == 3


def test_same_seed_same_result_figure_for_figure(tmp_path):
    p = _scenario(tmp_path, CROSSER)
    _, a = _run(p)
    _, b = _run(p)
    _, c = _run(p, seed=99)
    for r in (a, b, c):
        for k in WALL_CLOCK_KEYS:
            r.pop(k, None)
    assert a == b
    assert a != c  # the seed matters (noise, slip)


def test_an_obstacle_that_walks_into_the_robot_is_a_collision(tmp_path):
    # goal unreachable in the time: the robot waits at the crossing; the walker hits it
    extra = ("obstacles:\n  - {shape: circle, radius_m: 0.25, path: [[1.0, 2.5], [1.0, 0.3]], "
             "speed_mps: 0.5, mode: once}\n")
    _, r = _run(_scenario(tmp_path, extra, goal="[1.0, 3.0]", limit=8))
    assert r["collisions"] >= 1 and r["collision_events"][0]["what"] == "obstacle 0 (circle)"
    assert r["min_clearance_m"] <= 0.0


def test_cli_sim_writes_json_and_plot(tmp_path, capsys):
    p = _scenario(tmp_path, CROSSER)
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    assert main(["sim", str(p), "--config", str(CFG), "--seed", "2", "--json", str(out),
                 "--plot", str(png), "--mode", "interim"]) == 0
    data = json.loads(out.read_text())
    try:
        import robotnav.planning.metrics  # noqa: F401  (turning points come from the planner's metric)
        need = KEYS
    except ImportError:
        need = KEYS - {"turning_points"}
    assert need <= set(data)
    assert data["seed"] == 2 and png.stat().st_size > 1000
    assert "reached" in capsys.readouterr().out
