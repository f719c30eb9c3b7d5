"""DWA's direction-change term (``epsilon_smooth``, issue 15): it scores how little a candidate
turns the previous command's direction of travel, costs nothing for speed changes, and forgets
the previous command after a stop or a reset."""

import math

import numpy as np
import pytest

from robotnav.config import LimitsConfig
from robotnav.control import critics
from robotnav.control.dwa import DWAController
from robotnav.control.kinematics import MecanumKinematics
from robotnav.control.params import DWAParams
from robotnav.core.types import Pose2D, Twist2D

MEC = MecanumKinematics(0.0485, 0.095, 0.105)
LIMITS = LimitsConfig(max_vx_mps=0.5, max_vy_mps=0.4, max_wz_radps=1.5, max_ax_mps2=1.0,
                      max_ay_mps2=1.0, max_alpha_radps2=3.0, max_wheel_speed_radps=30.0, min_vx_mps=-0.2)


def test_smooth_scores_the_turn_from_the_previous_direction_and_ignores_speed():
    cx = np.array([1.0, 0.2, 0.0, -1.0, 0.0])
    cy = np.array([0.0, 0.0, 1.0, 0.0, 0.0])
    s = critics.smooth(cx, cy, previous_dir_rad=0.0)
    assert s[0] == pytest.approx(math.pi) and s[1] == pytest.approx(math.pi)  # slower, same way: no cost
    assert s[2] == pytest.approx(math.pi / 2) and s[3] == pytest.approx(0.0)
    assert s[4] == pytest.approx(math.pi / 2)  # standing still is neutral
    assert np.all(critics.smooth(cx, cy, None) == math.pi / 2)  # no previous direction: neutral


def _ctrl(eps):
    return DWAController(DWAParams(epsilon_smooth=eps), LIMITS, MEC, 0.18, 0.05)


def test_with_the_term_the_robot_keeps_its_course_towards_a_goal_that_jumps_aside():
    # moving along +x; the local goal jumps 45 degrees to the left: with the term it turns less
    pose, vel = Pose2D(0.0, 0.0, 0.0), Twist2D(0.4, 0.0, 0.0)
    turns = []
    for eps in (0.0, 3.0):
        c = _ctrl(eps)
        c.compute(pose, vel, (5.0, 0.0))                # establishes the previous direction (+x)
        r = c.compute(pose, vel, (3.0, 3.0))
        turns.append(abs(math.atan2(r.twist.vy, r.twist.vx)))
    assert turns[1] < turns[0]


def test_the_previous_direction_is_forgotten_after_a_reset_or_a_failed_cycle():
    c = _ctrl(1.0)
    c.compute(Pose2D(0.0, 0.0, 0.0), Twist2D(0.4, 0.0, 0.0), (5.0, 0.0))
    assert c._previous == pytest.approx(0.0, abs=0.05)
    c.reset()
    assert c._previous is None
    c.compute(Pose2D(0.0, 0.0, 0.0), Twist2D(0.4, 0.0, 0.0), (5.0, 0.0))
    c.compute(Pose2D(math.nan, 0.0, 0.0), Twist2D(), (5.0, 0.0))  # invalid input: a stop
    assert c._previous is None
