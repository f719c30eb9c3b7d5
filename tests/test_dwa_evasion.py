"""DWA when every reachable motion meets a moving obstacle's prediction: it evades, it does not
stand in the obstacle's way (a stopped robot gets run into just the same)."""

from __future__ import annotations

import math

import numpy as np

from robotnav.control import critics
from robotnav.control.dwa import EVADING, NO_ADMISSIBLE
from robotnav.core.types import Pose2D, Twist2D
from tests.test_dwa import controller, drive, gaps_to_obstacle, world


def _oncoming(t):
    """A 0.2 m disc walking straight at the robot's start (the origin) from 2 m at 1.2 m/s."""
    return [(0.0, 2.0 - 1.2 * t, 0.0, -1.2, 0.2)]


def test_a_fast_oncoming_obstacle_is_evaded_not_waited_for():
    ctrl = controller()
    first = ctrl.compute(Pose2D(), Twist2D(), (3.0, 0.0), dynamic_obstacles=_oncoming(0.0))
    # from standstill nothing reachable clears its predicted path within the horizon
    assert not first.admissible.any() and first.stats["dynamic_collisions"] == len(first.candidates)
    assert first.ok and first.reason == EVADING and not first.twist.is_zero()
    poses, _, results = drive(ctrl, (3.0, 0.0), 60, obstacles=_oncoming)
    gaps = gaps_to_obstacle(poses, _oncoming)
    assert gaps.min() > 0.0  # it got out of the way in time
    assert any(r.reason == EVADING for r in results)
    # standing still (the old answer to "no admissible trajectory") would have been run into
    still = gaps_to_obstacle([Pose2D()] * len(poses), _oncoming)
    assert still.min() < 0.0


def test_evasion_never_takes_a_statically_unsafe_motion():
    # a wall just ahead and to the side leaves only motions away from it; the obstacle comes anyway
    field = world([(0.25, -3.0, 0.4, 3.0)]).distance
    res = controller().compute(Pose2D(), Twist2D(0.5, 0, 0), (3.0, 0.0), static_field=field,
                               dynamic_obstacles=_oncoming(0.0))
    assert not res.ok and res.reason == NO_ADMISSIBLE and res.twist.is_zero()


def test_first_contact_time_of_an_approaching_disc():
    times = np.arange(1, 21) * 0.075
    px = np.zeros((20, 2), np.float32)  # two candidates standing at the origin ...
    py = np.zeros((20, 2), np.float32)
    px[:, 1] = 1.0 * times               # ... and one running away along x at 1 m/s
    obs = np.array([[0.0, 1.0, 0.0, -1.0, 0.2]])
    t = critics.first_contact_s(px, py, times, obs, 0.18)
    # contact when 1 - t <= 0.38: the first sample at or after 0.62 s
    assert t[0] == times[times >= 0.62 - 1e-6][0]
    assert math.isinf(t[1])
