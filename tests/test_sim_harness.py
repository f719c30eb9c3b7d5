"""The mission harness with the full stack: it reaches a goal, runs are deterministic, collisions
are recorded, the hybrid escapes a U-trap where DWA alone fails, and the CLI writes JSON/plots."""

import json
import pathlib

import numpy as np
import pytest

from robotnav.cli import main
from robotnav.config import load_config
from robotnav.runtime.sim_harness import WALL_CLOCK_KEYS, Mission
from robotnav.runtime.wiring import build_sim_stack
from robotnav.sim.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
CFG = ROOT / "config" / "sim.yaml"
KEYS = {"reached", "time_s", "path_length_m", "turning_points", "collisions", "min_clearance_m",
        "end_error_m", "wall_s", "loc_rmse_m", "loc_final_error_m", "cycle_ms_p50", "cycle_ms_p99",
        "overruns", "safety_stops", "track_pos_rmse_m", "false_tracks"}


def _scenario(tmp_path, extra="", goal="[3.5, 1.6]", limit=25, start="[1.0, 1.0, 0.0]",
              map_name="lab"):
    p = tmp_path / "short.yaml"
    p.write_text(f"map: {ROOT / 'config/maps' / (map_name + '.yaml')}\nstart: {start}\ngoal: {goal}\n"
                 f"time_limit_s: {limit}\nseed: 4\n{extra}")
    return p


CROSSER = ("obstacles:\n  - {shape: circle, radius_m: 0.25, path: [[2.3, 0.4], [2.3, 2.6]], "
           "speed_mps: 0.8, mode: pingpong}\n")


def _run(path, seed=None, factory=build_sim_stack, mode="hybrid", cfg=None):
    cfg = cfg or load_config(CFG)
    m = Mission(cfg, load_scenario(path, cfg.geometry.footprint_radius_m), seed=seed)
    return m, m.run(factory, mode=mode)


def test_full_stack_drives_a_short_scenario_to_the_goal(tmp_path):
    m, r = _run(_scenario(tmp_path))
    assert r["reached"] and r["stack_outcome"] == "reached" and r["collisions"] == 0
    assert r["end_error_m"] < 0.08
    assert r["path_length_m"] == pytest.approx(2.58, abs=0.3)  # about the straight line
    assert r["loc_rmse_m"] < 0.05
    tr = m.recorder.trace()
    assert tr["true_pose"].shape == (r["control_cycles"], 3)
    assert np.all(np.isfinite(tr["est_pose"]))  # the stack's estimate, recorded every cycle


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


class StraightAhead:
    """A test stack that drives forward whatever it senses (to provoke a collision)."""

    def __init__(self, ctx):
        self.motors = ctx.motors
        self.finished = False

    def cycle(self, now, stages):
        self.motors.command([8.0, 8.0, 8.0, 8.0])
        return True


def test_a_drive_into_a_wall_is_recorded_as_a_collision(tmp_path):
    # facing the lab's detour wall (y = 6, x from 2.6 to 8), 1 m ahead
    _, r = _run(_scenario(tmp_path, goal="[3.0, 7.0]", start="[4.0, 5.0, 1.5707963]", limit=4),
                factory=StraightAhead)
    assert r["collisions"] >= 1 and r["min_clearance_m"] <= 0.0
    assert not r["reached"]


def test_hybrid_escapes_the_u_trap_where_dwa_alone_fails(tmp_path):
    # the paper's Figs. 12 and 15 on paper_grid: DWA heading for the goal ends in the pocket
    p = _scenario(tmp_path, goal="[10.0, 10.0]", start="[1.0, 0.0, 1.5707963]", limit=60,
                  map_name="paper_grid")
    _, dwa = _run(p, mode="dwa")
    _, hyb = _run(p, mode="hybrid")
    assert not dwa["reached"] and dwa["end_error_m"] > 2.0
    assert hyb["reached"] and hyb["collisions"] == 0 and hyb["time_s"] < 45


def test_cli_sim_writes_json_and_plot(tmp_path, capsys):
    p = _scenario(tmp_path, CROSSER)
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    assert main(["sim", str(p), "--config", str(CFG), "--seed", "2", "--json", str(out),
                 "--plot", str(png)]) == 0
    data = json.loads(out.read_text())
    assert KEYS <= set(data)
    assert data["seed"] == 2 and data["mode"] == "hybrid" and png.stat().st_size > 1000
    assert "reached" in capsys.readouterr().out
    # the driven path at 10 Hz from the truth: enough to recompute the path figures
    path = np.array(data["driven_path"])
    assert path.shape[1] == 4 and len(path) == pytest.approx(data["time_s"] * 10, abs=2)
    assert np.allclose(np.diff(path[:, 0]), 0.1, atol=0.026)  # every 0.1 s (on the 20 Hz cycle grid)
    assert np.allclose(path[0, 1:], [1.0, 1.0, 0.0], atol=0.01) and np.allclose(path[-1, 1:], data["end_pose"], atol=0.03)
    from robotnav.planning.metrics import path_length, trajectory_metrics

    assert path_length(path[:, 1:3]) == pytest.approx(data["path_length_m"], rel=0.02)
    m = trajectory_metrics(path[:, 1:3])  # the shape figures are those of the published rows
    assert m.turning_points == data["turning_points"]
    assert m.total_turn_rad == pytest.approx(data["total_turn_rad"], abs=1e-5)
