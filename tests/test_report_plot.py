"""Plots and animation of a run (robotnav.report): the trace of a short simulated run holds the
first plan and the replans, the people's tracks and bounded animation frames; the plot draws
what the trace holds and its legend names exactly that; the closest approaches are the right
ones; the GIF has the expected frames; bad outputs are one line."""

from __future__ import annotations

import errno
import pathlib

import numpy as np
import pytest
from PIL import Image

from robotnav.cli import main
from robotnav.config import load_config
from robotnav.core.errors import UsageError
from robotnav.core.types import Pose2D
from robotnav.maps.grid import OccupancyGrid
from robotnav.report.animate import animate_trace, frame_times
from robotnav.report.plot import closest_approaches, plot_trace
from robotnav.report.trace import RunTrace, trace_from_mission
from robotnav.runtime.sim_harness import Mission
from robotnav.runtime.wiring import build_sim_stack
from robotnav.sim.recorder import FrameBuffer, PlanHistory
from robotnav.sim.scenario import load_scenario

ROOT = pathlib.Path(__file__).resolve().parents[1]
CFG = ROOT / "config" / "sim.yaml"
FRAMES = 40


def _scenario(tmp_path: pathlib.Path, limit: float = 20.0) -> pathlib.Path:
    p = tmp_path / "crossing.yaml"
    p.write_text(f"map: {ROOT / 'config/maps/lab.yaml'}\nstart: [1.0, 1.0, 0.0]\ngoal: [3.0, 1.4]\n"
                 f"time_limit_s: {limit}\nseed: 4\nobstacles:\n"
                 "  - {shape: circle, radius_m: 0.25, path: [[2.0, 2.6], [2.0, 0.2]], "
                 "speed_mps: 0.8, mode: once}\n")
    return p


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One short simulated run with a person crossing, recorded with animation frames."""
    cfg = load_config(CFG)
    sc = load_scenario(_scenario(tmp_path_factory.mktemp("report")), cfg.geometry.footprint_radius_m)
    m = Mission(cfg, sc, frames=FRAMES)
    result = m.run(build_sim_stack, mode="hybrid")
    return m, result, trace_from_mission(m, result)


def test_the_trace_holds_the_run(run):
    m, result, tr = run
    n = result["control_cycles"]
    assert tr.truth.shape == (n, 4) and tr.estimate.shape == (n, 4) and tr.speed_mps.shape == (n,)
    assert np.all(np.diff(tr.truth[:, 0]) > 0)
    assert tr.start == (1.0, 1.0, 0.0) and tr.goal == (3.0, 1.4)
    assert "hybrid" in tr.title and ("reached" in tr.title)
    # the first plan of the goal and the one applied at the end, in time order
    nav = m.stack.navigator
    assert np.array_equal(tr.plans[0][1], nav.paths.first.points)
    assert np.array_equal(tr.plans[-1][1], nav.path.points)
    assert len(tr.plans) >= 2 and np.all(np.diff([t for t, _ in tr.plans]) > 0)
    # the person where the world had them
    (person,) = tr.people
    ob = m.world.obstacles.obstacles[0]
    want = np.array([ob.position(t) for t in person[:, 0]])
    assert np.allclose(person[:, 1:], want)
    # animation frames: bounded, each DWA fan starting at the robot's estimate of the cycle the
    # DWA ran in: this one or the one before (a split-scan cycle re-issues the last command)
    assert FRAMES // 2 <= len(tr.scans) <= FRAMES and len(tr.dwa) == len(tr.scans)
    fans = [(t, c) for t, c in tr.dwa if c]
    assert fans
    for t, c in fans:
        k = int(np.searchsorted(tr.estimate[:, 0], t))
        assert tr.estimate[k, 0] == t
        d = np.hypot(*(tr.estimate[max(k - 1, 0):k + 1, 1:3] - c[0][0]).T)
        assert d.min() < 1e-9, (t, d)


def test_the_plot_draws_every_plan_and_names_only_what_is_drawn(run, tmp_path):
    _, _, tr = run
    out = tmp_path / "run.png"
    drawn = plot_trace(tr, out)
    assert out.stat().st_size > 10_000 and Image.open(out).format == "PNG"
    replans = len(tr.plans) - 1
    assert drawn.legend == [f"replans ({replans})", "first plan", "driven (truth)", "estimate", "people",
                            "person at closest approach", "robot at that moment",
                            f"time marks every {drawn.time_mark_step_s:g} s", "start", "goal"]
    assert len(drawn.plans) == len(tr.plans)
    assert np.array_equal(drawn.plans[0], tr.plans[0][1])  # the first plan, whole
    assert all(np.array_equal(a, b) for a, (_, b) in zip(drawn.plans[1:], tr.plans[1:], strict=True))
    assert drawn.driven_points == len(tr.truth) and drawn.estimate_drawn
    assert drawn.colour_by == "speed"


def test_closest_approach_is_the_nearest_moment(run):
    _, _, tr = run
    (c,) = closest_approaches(tr)
    person = tr.people[0]
    assert np.array_equal(person[:, 0], tr.truth[:, 0])  # both sampled per cycle in simulation
    d = np.hypot(*(tr.truth[:, 1:3] - person[:, 1:3]).T)
    k = int(np.argmin(d))
    assert c.t_s == tr.truth[k, 0] and c.distance_m == pytest.approx(d[k])
    assert c.robot_xy == pytest.approx(tuple(tr.truth[k, 1:3]))
    assert c.person_xy == pytest.approx(tuple(person[k, 1:3]))


def test_the_gif_has_the_frames_asked_for(run, tmp_path):
    _, _, tr = run
    out = tmp_path / "run.gif"
    anim = animate_trace(tr, out, max_frames=12)
    im = Image.open(out)
    assert im.format == "GIF" and im.n_frames == anim.frames == 12
    assert anim.times_s[0] == tr.scans[0][0] and anim.times_s[-1] == tr.scans[-1][0]
    assert anim.legend == ["goal", "current plan", "scan", "DWA candidates", "DWA chosen",
                           "robot (truth)", "estimate", "people"]


# synthetic traces: exact geometry, no simulation ----------------------------------------------

def _line_trace(people=(), plans=None, truth=True) -> RunTrace:
    """The robot drives along y = 0 from x = 0 to 10 at 1 m/s, sampled at 10 Hz."""
    t = np.arange(0.0, 10.0001, 0.1)
    rows = np.column_stack([t, t, np.zeros_like(t), np.zeros_like(t)])
    grid = OccupancyGrid(np.zeros((40, 240), dtype=bool), 0.05, Pose2D(-1.0, -1.0, 0.0))
    return RunTrace(grid=grid, truth=rows if truth else np.zeros((0, 4)), estimate=rows.copy(),
                    speed_mps=np.ones(len(t)), plans=list(plans or []), people=list(people), scans=[],
                    dwa=[], start=(0.0, 0.0, 0.0), goal=(10.0, 0.0), title="synthetic")


def test_closest_approach_interpolates_a_person_sampled_on_their_own_clock():
    standing = np.array([[0.0, 5.0, 1.0], [10.0, 5.0, 1.0]])   # two samples only
    walker = np.column_stack([np.arange(2.0, 8.01, 0.5), np.full(13, 9.0), np.linspace(-3.0, 3.0, 13)])
    a, b = closest_approaches(_line_trace(people=[standing, walker]))
    assert (a.person, a.t_s, a.distance_m) == (0, pytest.approx(5.0), pytest.approx(1.0))
    assert a.robot_xy == pytest.approx((5.0, 0.0)) and a.person_xy == pytest.approx((5.0, 1.0))
    # the walker is at y = t - 5: at t = 7 they are at (9, 2) while the robot is at (7, 0)
    d = [np.hypot(9.0 - t, t - 5.0) for t in np.arange(2.0, 8.0001, 0.1)]
    assert b.distance_m == pytest.approx(min(d)) and b.t_s == pytest.approx(7.0)


def test_a_real_robot_trace_names_only_what_it_has(tmp_path):
    drawn = plot_trace(_line_trace(truth=False), tmp_path / "real.png")
    assert drawn.legend == ["driven (estimate)", f"time marks every {drawn.time_mark_step_s:g} s",
                            "start", "goal"]
    assert drawn.plans == [] and not drawn.estimate_drawn and drawn.closest == []


def test_plans_are_drawn_first_then_the_replans(tmp_path):
    plans = [(0.0, np.array([[0.0, 0.0], [10.0, 0.0]])), (2.0, np.array([[2.0, 0.0], [10.0, 0.5]])),
             (4.0, np.array([[4.0, 0.0], [10.0, 0.0]]))]
    drawn = plot_trace(_line_trace(plans=plans), tmp_path / "p.svg", colour_by="time")
    assert drawn.legend[:2] == ["replans (2)", "first plan"]
    assert [p.tolist() for p in drawn.plans] == [p.tolist() for _, p in plans]
    assert drawn.colour_by == "time"


def test_without_frames_the_gif_samples_the_driven_path(tmp_path):
    tr = _line_trace()
    assert len(frame_times(tr, 500)) == len(tr.truth)
    times = frame_times(tr, 7)
    assert len(times) == 7 and times[0] == 0.0 and times[-1] == pytest.approx(10.0)
    out = tmp_path / "line.gif"
    anim = animate_trace(tr, out, max_frames=7)
    assert Image.open(out).n_frames == anim.frames == 7
    assert anim.legend == ["goal", "robot (truth)", "estimate"]


# the recorder's bounded histories ---------------------------------------------------------------

class _Path:
    def __init__(self, x: float) -> None:
        self.points = np.array([[x, 0.0], [x + 1.0, 0.0]])


def test_plan_history_keeps_the_first_and_the_latest():
    h = PlanHistory(keep=4)
    paths = [_Path(float(i)) for i in range(10)]
    for cycle in range(40):   # each path stays applied for 4 cycles: seen once
        h.observe(cycle * 0.05, paths[cycle // 4])
    got = h.items()
    assert h.count == 10 and [p[0, 0] for _, p in got] == [0.0, 7.0, 8.0, 9.0]
    assert [t for t, _ in got] == pytest.approx([0.0, 1.4, 1.6, 1.8])


class _Stack:
    last_dwa = None
    scan_points_map = np.zeros((3, 2))


def test_frame_buffer_is_bounded_and_evenly_spaced():
    fb = FrameBuffer(max_frames=50)
    for cycle in range(1000):
        fb.on_cycle(cycle, cycle * 0.05, _Stack())
    t = np.array([f.t for f in fb.frames])
    assert 25 <= len(t) <= 50 and t[0] == 0.0
    assert np.allclose(np.diff(t), fb.stride * 0.05)


# outputs -----------------------------------------------------------------------------------------

def test_outputs_that_cannot_be_written_are_one_line(tmp_path, monkeypatch):
    tr = _line_trace()
    folder = tmp_path / "folder.png"
    folder.mkdir()
    with pytest.raises(UsageError, match=r"^--plot: cannot write .*folder\.png \(Is a directory\)$"):
        plot_trace(tr, folder)

    import PIL.Image

    def full(*a, **k):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(PIL.Image.Image, "save", full)
    with pytest.raises(UsageError, match=r"^--animate: cannot write .*x\.gif \(No space left on device\)$"):
        animate_trace(tr, tmp_path / "x.gif", max_frames=3)


def test_sim_refuses_an_animation_that_is_not_a_gif_before_simulating(capsys, tmp_path):
    code = main(["sim", str(_scenario(tmp_path)), "--config", str(CFG), "--animate", str(tmp_path / "a.png")])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.strip() == f"robotnav: --animate: expected a file name ending in .gif, got '{tmp_path / 'a.png'}'"


def test_sim_writes_the_plot_and_the_animation(capsys, tmp_path):
    png, gif, js = tmp_path / "out" / "r.png", tmp_path / "out" / "r.gif", tmp_path / "r.json"
    # a 2 s run does not reach the goal (exit 1): its plot and animation are written all the same
    assert main(["sim", str(_scenario(tmp_path, limit=2.0)), "--config", str(CFG), "--json", str(js),
                 "--plot", str(png), "--animate", str(gif)]) == 1
    import json

    cycles = json.loads(js.read_text())["control_cycles"]
    out = capsys.readouterr().out
    assert f"wrote {png}" in out and f"wrote {gif} ({cycles} frames)" in out
    assert Image.open(png).format == "PNG" and Image.open(gif).n_frames == cycles  # 2 s: < 300
