"""What the loop, the stack and the recorder keep per cycle stays bounded on a long run, and the
whole-run figures are still exact (running statistics, not the kept window)."""

from __future__ import annotations

import itertools
import math
import types

import numpy as np
import pytest

from robotnav.core.clock import SimClock
from robotnav.core.types import Pose2D
from robotnav.runtime.loop import ControlLoop, RingBuffer
from robotnav.sim.recorder import Recorder


def test_ring_buffer_keeps_the_last_values_oldest_first():
    r = RingBuffer(4)
    for x in range(10):
        r.append(float(x))
    assert r.total == 10 and len(r) == 4
    assert r.values().tolist() == [6.0, 7.0, 8.0, 9.0]
    r2 = RingBuffer(4)
    r2.append(1.0)
    assert r2.values().tolist() == [1.0]


class _Body:
    def __init__(self):
        self.n = 0

    def cycle(self, now, stages):
        self.n += 1
        with stages("work"):
            pass
        return True


def test_loop_timings_are_bounded_and_counts_cover_the_whole_run():
    clock = SimClock()
    # each timer read advances 1 ms, except that cycle 30 "takes" 80 ms (an overrun)
    ticks = itertools.count()
    t = {"now": 0.0}

    def timer():
        k = next(ticks)
        t["now"] += 0.08 if k == 4 * 30 + 3 else 0.001
        return t["now"]

    loop = ControlLoop(clock, _Body(), rate_hz=20, timer=timer, history=16)
    rep = loop.run(max_cycles=200)
    assert rep.cycles == 200 and rep.overruns == 1
    assert len(loop.cycle_s) == 16 and len(loop.stages.samples["work"]) == 16
    assert rep.cycle_ms_max > 50.0      # the overrun is older than the window, the maximum is not
    assert rep.cycle_ms_p99 < 50.0


def _world():
    w = types.SimpleNamespace(pose=Pose2D(0.0, 0.0, 0.0), obstacles=[], collisions=[])
    return w


class _Stack:
    estimated_pose: Pose2D | None = None
    current_tracks = None


def test_recorder_window_is_bounded_and_running_figures_are_exact():
    world, stack = _world(), _Stack()
    rec = Recorder(world, (5.0, 0.0), 0.15, capacity=10)
    errs = []
    for k in range(100):
        world.pose = Pose2D(0.01 * k, 0.0, 0.0)           # 1 cm per cycle along x
        e = 0.001 * (k % 7)
        errs.append(e)
        stack.estimated_pose = Pose2D(0.01 * k + e, 0.0, 0.0)
        rec.on_cycle(0.05 * k, stack)
    assert rec.cycles == 100
    tr = rec.trace()
    assert len(tr["t"]) == 10 and tr["t"][0] == pytest.approx(0.05 * 90)
    assert rec.path_length_m == pytest.approx(0.99)
    loc = rec.localization_figures()
    assert loc["loc_rmse_m"] == pytest.approx(math.sqrt(np.mean(np.square(errs))), abs=1e-6)
    assert loc["loc_max_error_m"] == pytest.approx(max(errs), abs=1e-6)
    assert loc["loc_final_error_m"] == pytest.approx(errs[-1], abs=1e-6)


def test_soak_refuses_a_non_positive_duration(capsys):
    from robotnav.cli import main

    assert main(["bench", "soak", "--hours", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--hours" in err[0]
