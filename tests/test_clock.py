import pytest

from robotnav.core.clock import MonotonicClock, PacedSimClock, SimClock


def test_sim_clock_advances_and_never_goes_back():
    c = SimClock(5.0)
    assert c.now() == 5.0
    c.advance(0.5)
    c.sleep_until(7.0)
    assert c.now() == 7.0
    c.sleep_until(6.0)  # already past: no change
    assert c.now() == 7.0
    with pytest.raises(ValueError):
        c.advance(-1)
    with pytest.raises(ValueError):
        c.set(1.0)


def test_monotonic_clock_is_monotonic():
    c = MonotonicClock()
    a = c.now()
    c.sleep_until(a - 1)  # past deadline returns at once
    assert c.now() >= a


class FakeWall:
    def __init__(self):
        self.t = 100.0
        self.waits = []

    def now(self):
        return self.t

    def sleep_until(self, t):
        self.waits.append(t)
        self.t = max(self.t, t)


def test_paced_clock_waits_for_the_wall():
    wall = FakeWall()
    c = PacedSimClock(0.0, wall=wall)
    c.sleep_until(0.25)
    assert wall.waits == [100.25] and c.now() == 0.25
