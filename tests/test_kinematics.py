import math

import numpy as np
import pytest

from robotnav.control.kinematics import DifferentialKinematics, MecanumKinematics, integrate_twist
from robotnav.core.types import Pose2D, Twist2D

MEC = MecanumKinematics(0.05, 0.1, 0.12)


@pytest.mark.parametrize("tw", [Twist2D(0.3, 0, 0), Twist2D(0, 0.2, 0), Twist2D(0, 0, 1.0),
                                Twist2D(0.2, -0.1, 0.7)])
def test_mecanum_forward_inverts_inverse(tw):
    back = MEC.forward(MEC.inverse(tw))
    np.testing.assert_allclose(back.as_array(), tw.as_array(), atol=1e-12)


def test_mecanum_wheel_patterns():
    fwd = MEC.inverse(Twist2D(0.5, 0, 0))
    assert np.allclose(fwd, 10.0)  # all wheels forward at v / r
    left = MEC.inverse(Twist2D(0, 0.5, 0))
    assert np.allclose(left, [-10, 10, 10, -10])  # strafing left: FL and RR backwards
    ccw = MEC.inverse(Twist2D(0, 0, 1.0))
    assert ccw[0] < 0 and ccw[1] > 0 and ccw[2] < 0 and ccw[3] > 0  # left side back, right forward


def test_vectorised_matches_scalar():
    v = np.array([[0.1, 0.2, 0.3], [-0.3, 0.0, 1.0]])
    np.testing.assert_allclose(MEC.inverse_array(v), [MEC.inverse(Twist2D(*r)) for r in v])
    dk = DifferentialKinematics(0.05, 0.12)
    np.testing.assert_allclose(dk.inverse_array(v[:, :]), [dk.inverse(Twist2D(r[0], 0, r[2])) for r in v])
    assert dk.forward(dk.inverse(Twist2D(0.3, 0, 0.5))).as_array() == pytest.approx([0.3, 0, 0.5])


def test_integrate_twist_arc_and_straight():
    p = integrate_twist(Pose2D(0, 0, 0), Twist2D(1.0, 0, 0), 2.0)
    assert (p.x, p.y, p.yaw) == pytest.approx((2.0, 0.0, 0.0))
    # a quarter circle of radius 1 m
    q = integrate_twist(Pose2D(0, 0, 0), Twist2D(1.0, 0, 1.0), math.pi / 2)
    assert (q.x, q.y, q.yaw) == pytest.approx((1.0, 1.0, math.pi / 2))
    # strafing left while facing +y moves towards -x
    s = integrate_twist(Pose2D(0, 0, math.pi / 2), Twist2D(0, 1.0, 0), 1.0)
    assert (s.x, s.y) == pytest.approx((-1.0, 0.0), abs=1e-12)
