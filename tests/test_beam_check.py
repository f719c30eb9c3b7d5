"""Negative evidence (robotnav.localization.beam_check): a beam agrees with the map only if it
stops at the first occupied cell on its way, within the tolerance."""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.types import Pose2D
from robotnav.localization.beam_check import CONSISTENT, SHORT, THROUGH, UNVERIFIABLE, BeamCheck
from robotnav.maps.grid import OccupancyGrid


def _corridor() -> OccupancyGrid:
    # 0.05 m cells, 4 m x 2 m: a wall at x = 3.0 m (column 60), another at x = 1.5 m (column 30)
    # with a gap in y 0.8 .. 1.2 m; the top row unknown
    occ = np.zeros((40, 80), dtype=bool)
    occ[:, 60] = True
    occ[:, 30] = True
    occ[16:24, 30] = False
    unknown = np.zeros_like(occ)
    unknown[39, :] = True
    return OccupancyGrid(occ, 0.05, Pose2D(0.0, 0.0), unknown=unknown)


def test_each_beam_is_classified_by_where_it_stops_against_the_first_wall_on_its_way():
    bc = BeamCheck(_corridor(), 0.05, 0.0)
    sensor = Pose2D(1.0, 1.0, 0.0)                     # left of the gap, facing +x
    # through the gap to the far wall (its face at 3.0 m: 2.0 m away)
    ranges = np.array([2.0, 2.02, 1.5, 2.5, 0.5])
    angles = np.zeros(5)
    codes = bc.classify(ranges, angles, sensor)
    assert codes.tolist() == [CONSISTENT, CONSISTENT, SHORT, THROUGH, SHORT]
    # off the gap (y = 0.5): the near wall at 1.5 m stops the beam; a 2 m return passed through it
    codes = bc.classify(np.array([0.5, 2.0]), np.zeros(2), Pose2D(1.0, 0.5, 0.0))
    assert codes.tolist() == [CONSISTENT, THROUGH]
    # straight up into the unknown row before any wall: nothing to say
    assert bc.classify(np.array([3.0]), np.array([math.pi / 2]), Pose2D(0.5, 1.0, 0.0)).tolist() == [UNVERIFIABLE]


def test_the_sensor_pose_turns_the_beams_and_the_counts_leave_out_unverifiable_ones():
    bc = BeamCheck(_corridor(), 0.05, 0.0)
    # a sensor at (1.0, 1.0) yawed +90 deg: a beam at -90 deg in its frame points along +x
    sensor = Pose2D(1.0, 1.0, math.pi / 2)
    assert bc.classify(np.array([2.0]), np.array([-math.pi / 2]), sensor).tolist() == [CONSISTENT]
    bad, checked = bc.contradicted(np.array([2.0, 2.5, 3.0]), np.array([-math.pi / 2, -math.pi / 2, 0.0]), sensor)
    assert (bad, checked) == (1, 2)


def test_the_tolerance_grows_with_the_range():
    grid = _corridor()
    sensor = Pose2D(1.0, 1.0, 0.0)
    assert BeamCheck(grid, 0.05, 0.0).classify(np.array([2.15]), np.zeros(1), sensor).tolist() == [THROUGH]
    assert BeamCheck(grid, 0.05, 0.1).classify(np.array([2.15]), np.zeros(1), sensor).tolist() == [CONSISTENT]
