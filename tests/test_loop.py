import itertools

import pytest

from robotnav.core.clock import SimClock
from robotnav.runtime.loop import ControlLoop


class Body:
    def __init__(self, clock, stop_after=None, work=None):
        self.times = []
        self.clock = clock
        self.stop_after = stop_after

    def cycle(self, now, stages):
        self.times.append(now)
        with stages("work"):
            pass
        return self.stop_after is None or len(self.times) < self.stop_after


def test_fixed_rate_absolute_deadlines_on_sim_clock():
    clock = SimClock(10.0)
    body = Body(clock)
    rep = ControlLoop(clock, body, rate_hz=20, timer=itertools.count(0, 0.001).__next__).run(max_cycles=5)
    assert body.times == pytest.approx([10.0, 10.05, 10.1, 10.15, 10.2], abs=1e-9)
    assert rep.cycles == 5 and rep.overruns == 0 and "work" in rep.stage_ms


def test_overrun_counted_and_body_can_end_loop():
    clock = SimClock()
    fake = itertools.count(0, 0.03)  # every timer read advances 30 ms: each cycle "takes" 60 ms
    body = Body(clock, stop_after=3)
    rep = ControlLoop(clock, body, rate_hz=20, timer=fake.__next__).run(max_cycles=100)
    assert rep.cycles == 3 and rep.overruns == 3


def test_request_stop():
    clock = SimClock()

    class Stopper:
        def __init__(self):
            self.n = 0

        def cycle(self, now, stages):
            self.n += 1
            if self.n == 2:
                loop.request_stop()
            return True

    b = Stopper()
    loop = ControlLoop(clock, b, rate_hz=10)
    loop.run()
    assert b.n == 2


class _Cycle:
    """A reference cycle: collectable only by the cyclic collector."""

    def __init__(self):
        self.me = self


def test_freeze_gc_freezes_what_lives_at_start_for_the_run_only():
    import gc
    import weakref

    clock = SimClock(0.0)
    seen = []

    class Freezer(Body):
        def cycle(self, now, stages):
            seen.append(gc.get_freeze_count())
            garbage = _Cycle()
            ref = weakref.ref(garbage)
            del garbage
            gc.collect()
            seen.append(ref() is None)  # garbage made during the run is still collected
            return super().cycle(now, stages)

    old = _Cycle()
    old_ref = weakref.ref(old)
    del old  # garbage before the start: collected, not frozen
    ControlLoop(clock, Freezer(clock, stop_after=2), rate_hz=20, freeze_gc=True).run()
    assert old_ref() is None
    assert seen[0] > 1000 and seen[1] is True  # the modules and the test's objects are frozen
    assert gc.get_freeze_count() == 0  # unfrozen when the loop returns
    seen.clear()
    ControlLoop(clock, Freezer(clock, stop_after=1), rate_hz=20).run()
    assert seen[0] == 0  # off unless asked


def test_a_loop_run_in_slices_collects_on_its_first_slice_only(monkeypatch):
    import gc

    calls = []
    monkeypatch.setattr(gc, "collect", lambda *a: calls.append(a) or 0)
    clock = SimClock(0.0)
    loop = ControlLoop(clock, Body(clock), rate_hz=20, freeze_gc=True)
    for _ in range(3):
        loop.run(max_cycles=1)
        assert gc.get_freeze_count() == 0  # unfrozen after every slice
    assert [a for a in calls if not a] == [()]  # one full collection (collect_due's take a generation)


def test_with_freeze_gc_collections_fall_between_cycles_and_still_free_cyclic_garbage():
    import gc
    import weakref

    clock = SimClock(0.0)
    in_cycle = [False]
    during, between = [], []
    refs: list = []

    def watch(phase, info):
        if phase == "start":
            (during if in_cycle[0] else between).append(info["generation"])

    class Litter(Body):
        def cycle(self, now, stages):
            in_cycle[0] = True
            for _ in range(300):  # reference cycles: only the cyclic collector frees them
                g = _Cycle()
                refs.append(weakref.ref(g))
            del g
            in_cycle[0] = False
            return super().cycle(now, stages)

    was_enabled = gc.isenabled()
    gc.callbacks.append(watch)
    try:
        ControlLoop(clock, Litter(clock, stop_after=40), rate_hz=20, freeze_gc=True).run()
    finally:
        gc.callbacks.remove(watch)
    assert during == []                           # never inside a cycle
    assert len(between) >= 10 and 1 in between    # but as often as the collector would, gen 1 too
    alive = sum(r() is not None for r in refs)
    assert alive <= gc.get_threshold()[0] + 300   # what the last collection left, at most
    assert gc.isenabled() == was_enabled          # the automatic collector back as it was
