import math

import numpy as np
import pytest

from robotnav.core.types import LaserScan, Path, Pose2D, Twist2D, WheelState, wrap_angle


@pytest.mark.parametrize("a", [-10.0, -math.pi, -3.0, 0.0, 1.0, math.pi, 3 * math.pi, 7.5, -7.5])
def test_wrap_angle_range_and_equivalence(a):
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-12)


def test_wrap_angle_array_matches_scalar():
    a = np.array([-math.pi, math.pi, -3 * math.pi, 0.5, 9.0])
    np.testing.assert_allclose(wrap_angle(a), [wrap_angle(float(x)) for x in a])
    assert wrap_angle(-math.pi) == math.pi


def test_pose_yaw_is_wrapped_and_compose_inverse_roundtrip():
    p = Pose2D(1.0, 2.0, 4.0)
    assert -math.pi < p.yaw <= math.pi
    q = Pose2D(0.3, -0.2, 0.7)
    r = p.compose(q).compose(q.inverse())
    assert math.isclose(r.x, p.x, abs_tol=1e-12) and math.isclose(r.y, p.y, abs_tol=1e-12)
    assert math.isclose(r.yaw, p.yaw, abs_tol=1e-12)


def test_pose_transform_points_ros_convention():
    # robot facing +y (yaw = +90 deg, CCW): a point 1 m ahead (x forward) lies at +y in the map
    p = Pose2D(0.0, 0.0, math.pi / 2)
    out = p.transform_points(np.array([[1.0, 0.0], [0.0, 1.0]]))
    np.testing.assert_allclose(out, [[0.0, 1.0], [-1.0, 0.0]], atol=1e-12)


def test_scan_validates_shapes_and_masks_invalid():
    s = LaserScan(0.0, [0.0, 1.0, 2.0, 3.0], [1.0, np.nan, 0.0, 20.0], [0, 0.01, 0.02, 0.03])
    assert s.valid_mask().tolist() == [True, False, False, False]
    with pytest.raises(ValueError):
        LaserScan(0.0, [0.0, 1.0], [1.0], [0.0, 0.0])
    with pytest.raises(ValueError):
        s.ranges[0] = 3.0  # read-only


def test_wheel_state_and_path():
    with pytest.raises(ValueError):
        WheelState(0.0, [1, 2, 3], [0, 0, 0])
    path = Path([[0, 0], [3, 4]])
    assert path.length_m() == pytest.approx(5.0)
    assert Twist2D().is_zero() and not Twist2D(vx=0.1).is_zero()


def test_a_scans_valid_mask_is_shared_and_no_consumer_can_change_it():
    """The localiser, perception and the safety layer each ask for the mask of one scan: it is
    computed once, and a consumer writing into it fails instead of changing the others' view."""
    s = LaserScan(0.0, np.array([0.0, 0.1, 0.2]), np.array([1.0, np.nan, 20.0]), np.zeros(3), range_max=12.0)
    m = s.valid_mask()
    assert m.tolist() == [True, False, False] and s.valid_mask() is m
    with pytest.raises(ValueError):
        m[1] = True
    assert s.valid_mask().tolist() == [True, False, False]


def test_a_scan_copies_what_could_change_and_shares_what_cannot():
    a = np.linspace(-3.0, 3.0, 8)
    scan = LaserScan(0.0, a, np.ones(8), np.zeros(8))
    a[0] = 9.0  # the driver reuses its buffer: the scan keeps what it was given
    assert scan.angles[0] == -3.0 and not scan.angles.flags.writeable
    fixed = np.arange(8) * 0.75 - 3.0
    fixed.setflags(write=False)  # a driver's fixed beam angles: no one can change them
    assert LaserScan(0.0, fixed, np.ones(8), np.zeros(8)).angles is fixed
    view = np.linspace(-3.0, 3.0, 16)[::2]
    view.setflags(write=False)  # read-only, but its base is not: copied
    assert LaserScan(0.0, view, np.ones(8), np.zeros(8)).angles is not view


def test_beam_trig_follows_the_angles_whether_shared_copied_or_changed():
    from robotnav.core.types import BeamTrig

    trig = BeamTrig()
    one, two = np.arange(8) * 0.75 - 3.0, np.arange(8) * 0.5 - 2.0
    for arr in (one, two):
        arr.setflags(write=False)
    base = np.linspace(-1.0, 1.0, 8)
    for angles in (one, one, two, one, base, base, two):
        c, s = trig(angles)
        assert np.array_equal(c, np.cos(angles)) and np.array_equal(s, np.sin(angles))
    base[3] = 0.5  # a writable array changed in place: recomputed, not taken from the last call
    c, _ = trig(base)
    assert c[3] == math.cos(0.5)
