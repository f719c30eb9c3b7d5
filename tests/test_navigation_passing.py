"""Passing people head-on (robotnav.navigation.passing): keep to one side of the path with a gap,
pull over and wait when the room is short, keep right in a narrow passage, leave the local goal
alone otherwise; and the key-point local goals of Fig. 14 with their blended corners."""

import numpy as np
import pytest

from robotnav.core.types import Path
from robotnav.maps.grid import OccupancyGrid
from robotnav.navigation.local_goal import LocalGoalSelector
from robotnav.navigation.params import PassingParams
from robotnav.navigation.passing import PassingPolicy

R_FP = 0.18


def corridor(width_m: float) -> OccupancyGrid:
    """12 m x 4 m, a corridor along x centred on y = 2 with ``width_m`` free (walls above/below)."""
    occ = np.zeros((80, 240), bool)
    ys = (np.arange(80) + 0.5) * 0.05
    occ[(ys < 2.0 - width_m / 2) | (ys > 2.0 + width_m / 2), :] = True
    return OccupancyGrid(occ, 0.05)


def straight_selector():
    xs = np.linspace(0.5, 11.5, 221)
    return LocalGoalSelector(Path(np.stack([xs, np.full_like(xs, 2.0)], 1), key_points=[[0.5, 2.0], [11.5, 2.0]]),
                             np.inf, 0.35)


def _adjust(grid, walkers, params=None, xy=(4.0, 2.0)):
    params = params or PassingParams()
    sel = straight_selector()
    xy = np.array(xy)
    local = sel.update(xy)
    return PassingPolicy(params, R_FP).adjust(xy, sel, local, 0.5, walkers, grid.distance), local


def test_an_oncoming_walker_on_the_path_moves_the_local_goal_right_with_the_gap():
    walker = [(6.5, 2.1, -0.6, 0.0, 0.2)]  # 2.5 m ahead, a little left of the path, coming
    d, _ = _adjust(corridor(2.0), walker)
    assert d.passing and d.room_ok and d.speed_limit_mps == pytest.approx(0.3)
    want = 2.1 - (0.2 + R_FP + 0.2)  # its lateral offset minus both radii and the gap
    assert d.local_goal[1] == pytest.approx(want, abs=1e-9) and d.local_goal[0] == pytest.approx(5.0)
    left, _ = _adjust(corridor(2.0), [(6.5, 1.7, -0.6, 0.0, 0.2)])  # walking right of the path
    assert left.local_goal[1] > 2.0  # then the robot takes the left


def test_no_room_for_the_gap_pulls_over_to_the_wall_and_waits():
    d, _ = _adjust(corridor(1.0), [(6.5, 2.27, -0.6, 0.0, 0.2)])
    assert d.passing and not d.room_ok and d.speed_limit_mps == pytest.approx(0.05)
    # as far right as the footprint keeps wall_clearance_m from the wall cells' centres (y 1.475)
    assert 1.475 + R_FP + 0.04 <= d.local_goal[1] <= 1.475 + R_FP + 0.04 + 0.021


@pytest.mark.parametrize("walker", [
    (6.5, 2.0, 0.6, 0.0, 0.2),      # walking away
    (1.5, 2.0, -0.6, 0.0, 0.2),     # behind
    (6.5, 3.2, -0.6, 0.0, 0.2),     # coming, but well clear to the left
    (9.5, 2.0, -0.6, 0.0, 0.2),     # beyond lookahead_m
    (6.5, 2.0, 0.0, -0.6, 0.2),     # crossing, not oncoming
])
def test_in_a_wide_room_nothing_changes_unless_someone_comes_at_the_robot(walker):
    d, local = _adjust(corridor(3.6), [walker])
    assert not d.passing and np.array_equal(d.local_goal, local) and d.speed_limit_mps == 0.5


def test_in_a_narrow_passage_the_robot_keeps_right_even_with_nobody_seen():
    d, local = _adjust(corridor(1.0), [])
    assert not d.passing and d.local_goal[1] < 2.0 - 0.25 and d.speed_limit_mps == 0.5
    wide, local = _adjust(corridor(1.6), [])
    assert np.array_equal(wide.local_goal, local)  # 1.6 m is not narrow (narrow_width_m 1.2)
    off, local = _adjust(corridor(1.0), [], PassingParams(narrow_width_m=0.0))
    assert np.array_equal(off.local_goal, local)


def l_path():
    xs = np.linspace(0, 4, 81)
    ys = np.linspace(0, 4, 81)[1:]
    pts = np.vstack([np.stack([xs, np.zeros_like(xs)], 1), np.stack([np.full_like(ys, 4.0), ys], 1)])
    return Path(pts, key_points=[[0, 0], [4, 0], [4, 4]])


def test_key_point_local_goals_are_the_key_points_however_far_blended_round_the_corner():
    sel = LocalGoalSelector(l_path(), np.inf, reached_m=0.3, blend_m=0.8)
    assert np.allclose(sel.update((0.0, 0.0)), [4.0, 0.0])      # 4 m away: still the key point
    assert np.allclose(sel.update((3.0, 0.0)), [4.0, 0.0])      # outside blend_m
    mid = sel.update((3.45, 0.0))                                # 0.55 m: half way through the blend
    assert mid[0] == pytest.approx(4.0) and mid[1] == pytest.approx(0.5 * 4.0)
    assert np.allclose(sel.update((3.75, 0.0)), [4.0, 4.0])     # within reached_m: the next one
