"""People in corridors (issue 15): in the 1 m corridor of ``corridor_oncoming`` the hybrid passes an
oncoming walker who keeps to one wall: no collision, at least 0.1 m from them, on its own side of
the corridor, without backing away, and at most 1.3x the time of the same run without the walker.

Two simulated missions of ~22 s each (simulated clock, faster than real time: a few seconds of
wall time together)."""

import dataclasses
import pathlib

import numpy as np
import pytest

from robotnav.config import load_config
from robotnav.runtime.sim_harness import Mission
from robotnav.runtime.wiring import build_sim_stack
from robotnav.sim.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "config" / "sim.yaml")
SCENARIO = load_scenario(ROOT / "config" / "scenarios" / "corridor_oncoming.yaml", CFG.geometry.footprint_radius_m)
CORRIDOR_X = (3.0, 9.0)     # the corridor_1m map: x = 3..9 m, free y = 1.5..2.5 m
CENTRE_Y = 2.0


def _run(scenario, cfg=CFG):
    m = Mission(cfg, scenario)
    return m, m.run(build_sim_stack, mode="hybrid")


@pytest.fixture(scope="module")
def runs():
    return _run(SCENARIO), _run(dataclasses.replace(SCENARIO, obstacles=()))


def _walker_figures(m):
    tr = m.recorder.trace()
    pose, walker = tr["true_pose"], tr["obstacles"][:, 0, :2]
    (w,) = SCENARIO.obstacles
    gap = np.hypot(*(pose[:, :2] - walker).T) - w.radius_m - CFG.geometry.footprint_radius_m
    return pose, walker, gap


def test_the_walker_keeps_to_one_wall_of_a_1m_corridor():
    (w,) = SCENARIO.obstacles
    g = SCENARIO.map
    free = [y for y in np.arange(0.025, 4.0, 0.05) if g.is_free((6.0, y))]
    assert min(free) == pytest.approx(1.525) and max(free) == pytest.approx(2.475)  # 1.0 m free
    assert w.path[0][1] + w.radius_m == pytest.approx(2.47)  # 0.03 m from the north wall


def test_hybrid_passes_the_oncoming_walker_on_its_own_side(runs):
    (m, r), (_, alone) = runs
    assert r["reached"] and alone["reached"]
    assert r["collisions"] == 0 and r["min_clearance_m"] > 0
    pose, walker, gap = _walker_figures(m)
    assert gap.min() >= 0.1, f"{gap.min():.3f} m from the walker"
    # while they meet inside the corridor (within 1.5 m along it), the robot is on its own half
    meeting = (np.abs(walker[:, 0] - pose[:, 0]) < 1.5) & (pose[:, 0] > CORRIDOR_X[0]) & (pose[:, 0] < CORRIDOR_X[1])
    assert meeting.sum() > 10  # they did meet in the corridor
    assert pose[meeting, 1].max() < CENTRE_Y - 0.1
    # slows or pulls over, never backs away: x never falls more than 0.1 m behind its best so far
    assert (np.maximum.accumulate(pose[:, 0]) - pose[:, 0]).max() < 0.1
    assert r["time_s"] <= 1.3 * alone["time_s"], (r["time_s"], alone["time_s"])
