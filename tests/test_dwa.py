"""Behaviour of the DWA controller: closed loops in tiny worlds, no simulator needed."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from robotnav.config import LimitsConfig
from robotnav.control.dwa import NO_ADMISSIBLE, DWAController, scan_points_map
from robotnav.control.kinematics import DifferentialKinematics, MecanumKinematics, integrate_twist
from robotnav.control.params import DWAParams
from robotnav.core.types import ZERO_TWIST, LaserScan, Pose2D, Twist2D
from robotnav.maps.grid import OccupancyGrid

LIMITS = LimitsConfig(max_vx_mps=0.5, max_vy_mps=0.4, max_wz_radps=1.5, max_ax_mps2=1.0,
                      max_ay_mps2=1.0, max_alpha_radps2=3.0, max_wheel_speed_radps=30.0, min_vx_mps=-0.2)
DIFF_LIMITS = dataclasses.replace(LIMITS, max_vy_mps=0.0)
R_FP = 0.18
DT = 0.05
ORIGIN = Pose2D()
MEC = MecanumKinematics(0.0485, 0.095, 0.105)
DIFF = DifferentialKinematics(0.0485, 0.105)


def controller(params: DWAParams | None = None, kin=MEC, limits=None) -> DWAController:
    limits = limits or (LIMITS if kin is MEC else DIFF_LIMITS)
    return DWAController(params or DWAParams(), limits, kin, R_FP, DT)


def world(boxes=(), size=(8.0, 6.0), origin=(-2.0, -3.0), res=0.05) -> OccupancyGrid:
    """A free map with filled axis-aligned boxes (xmin, ymin, xmax, ymax) in the map frame."""
    nx, ny = int(round(size[0] / res)), int(round(size[1] / res))
    occ = np.zeros((ny, nx), bool)
    cx = origin[0] + (np.arange(nx) + 0.5) * res
    cy = origin[1] + (np.arange(ny) + 0.5) * res
    for x0, y0, x1, y1 in boxes:
        occ[np.ix_((cy >= y0) & (cy <= y1), (cx >= x0) & (cx <= x1))] = True
    return OccupancyGrid(occ, res, Pose2D(*origin))


def box_outline(x0, y0, x1, y1, step=0.02) -> np.ndarray:
    """Points along the edges of a box, as a lidar would see them (all sides, for simplicity)."""
    xs = np.arange(x0, x1 + 1e-9, step)
    ys = np.arange(y0, y1 + 1e-9, step)
    return np.concatenate([np.column_stack([xs, np.full_like(xs, y0)]), np.column_stack([xs, np.full_like(xs, y1)]),
                           np.column_stack([np.full_like(ys, x0), ys]), np.column_stack([np.full_like(ys, x1), ys])])


def drive(ctrl, goal, cycles, pose=ORIGIN, velocity=ZERO_TWIST, *, field=None, points=None,
          obstacles=None, speed_limit=None, stop_within=None, limits=None):
    """Closed loop: command, hold for one period (exact arc), repeat. Returns poses, twists, results.

    ``limits``: the base cannot change speed faster than these accelerations (a stop takes its
    braking distance); without them each command is applied at once.
    """
    poses, twists, results = [pose], [velocity], []
    for i in range(cycles):
        t = i * DT
        obs = obstacles(t) if obstacles else ()
        lim = speed_limit(t) if callable(speed_limit) else speed_limit
        res = ctrl.compute(pose, velocity, goal, static_field=field, scan_points_xy=points,
                           dynamic_obstacles=obs, speed_limit_mps=lim)
        results.append(res)
        if limits is None:
            velocity = res.twist
            pose = integrate_twist(pose, velocity, DT)
        else:
            pose, velocity = _follow(pose, velocity, res.twist, limits)
        poses.append(pose)
        twists.append(velocity)
        if stop_within is not None and math.hypot(goal[0] - pose.x, goal[1] - pose.y) < stop_within:
            break
    return poses, twists, results


def _follow(pose, velocity, command, limits, substeps=10):
    """One period of a base whose velocity ramps towards ``command`` at its acceleration limits."""
    v = velocity.as_array()
    target = command.as_array()
    a = np.array([limits.max_ax_mps2, limits.max_ay_mps2, limits.max_alpha_radps2])
    h = DT / substeps
    for _ in range(substeps):
        nv = v + np.clip(target - v, -a * h, a * h)
        pose = integrate_twist(pose, Twist2D(*(0.5 * (v + nv))), h)
        v = nv
    return pose, Twist2D(*v)


def xy(poses):
    return np.array([[p.x, p.y] for p in poses])


# -- free space ------------------------------------------------------------------------------

def test_free_space_heads_straight_for_the_goal_at_the_speed_limit():
    poses, twists, results = drive(controller(), (6.0, 0.0), 40)
    assert all(r.ok for r in results)
    assert twists[-1].vx == pytest.approx(LIMITS.max_vx_mps, abs=1e-9)
    assert abs(twists[-1].vy) < 1e-9 and abs(twists[-1].wz) < 1e-9
    assert np.abs(xy(poses)[:, 1]).max() < 1e-6
    # the navigator's final-approach limit caps the speed
    _, twists, _ = drive(controller(), (6.0, 0.0), 40, speed_limit=0.3)
    assert twists[-1].vx == pytest.approx(0.3, abs=1e-6)
    assert max(math.hypot(t.vx, t.vy) for t in twists) <= 0.3 + 1e-9


def test_free_space_goal_at_an_angle_is_approached_along_the_straight_line():
    goal = np.array([3.0, 2.0])
    poses, _, _ = drive(controller(), goal, 200, stop_within=0.1)
    p = xy(poses)
    u = goal / np.linalg.norm(goal)
    cross = np.abs(p[:, 0] * u[1] - p[:, 1] * u[0])
    assert np.linalg.norm(p[-1] - goal) < 0.1
    assert cross.max() < 0.03
    # it holds its heading (yaw_mode: hold) rather than twirling
    yaw = np.array([q.yaw for q in poses])
    assert np.abs(np.diff(yaw)).sum() < 0.5


def test_close_goal_is_reached_without_orbiting_or_overshooting():
    poses, twists, _ = drive(controller(), (0.3, 0.0), 120)
    p = xy(poses)
    assert np.linalg.norm(p[-1] - [0.3, 0.0]) < 0.05
    assert p[:, 0].max() < 0.3 + 0.05
    assert math.hypot(twists[-1].vx, twists[-1].vy) < 0.03
    # arriving: the last second is spent near the goal, not circling it
    assert np.linalg.norm(p[-20:] - [0.3, 0.0], axis=1).max() < 0.08


def test_window_from_standstill_contains_motion_and_respects_eq_11():
    ctrl = controller()
    v = ctrl.candidates(Twist2D())
    assert len(v) == 9 * 7 * 9
    assert np.abs(v[:, 0]).max() == pytest.approx(LIMITS.max_ax_mps2 * DT)
    assert np.abs(v[:, 1]).max() == pytest.approx(LIMITS.max_ay_mps2 * DT)
    assert np.abs(v[:, 2]).max() == pytest.approx(LIMITS.max_alpha_radps2 * DT)
    assert (np.abs(v[:, :2]).sum(axis=1) > 0).sum() > len(v) // 2
    # at the speed limit the window does not exceed it (eq. 10)
    v = ctrl.candidates(Twist2D(0.5, 0.4, 1.5))
    assert v[:, 0].max() <= 0.5 and v[:, 1].max() <= 0.4 and v[:, 2].max() <= 1.5


def test_acceleration_limits_hold_between_consecutive_commands():
    field = world([(1.3, -0.3, 1.7, 0.1)]).distance
    # the speed limit drops from 0.5 to 0.15 m/s half-way (the navigator's final approach)
    _, twists, results = drive(controller(), (3.0, 0.0), 160, field=field,
                               speed_limit=lambda t: 0.5 if t < 2.0 else 0.15)
    assert all(r.ok for r in results)
    a = np.array([t.as_array() for t in twists])
    d = np.abs(np.diff(a, axis=0))
    eps = 1e-9
    assert d[:, 0].max() <= LIMITS.max_ax_mps2 * DT + eps
    assert d[:, 1].max() <= LIMITS.max_ay_mps2 * DT + eps
    assert d[:, 2].max() <= LIMITS.max_alpha_radps2 * DT + eps
    assert np.abs(a[-1, :2]).max() <= 0.15 + eps


# -- static obstacles ------------------------------------------------------------------------

def rotated_wall_field():
    """The same wall in a map whose origin is rotated by 90 degrees (grid x along map +y)."""
    res = 0.05
    ny, nx = 160, 120  # grid ly 0..8 m runs along map -x from x = 2; grid lx 0..6 m along map +y
    occ = np.zeros((ny, nx), bool)
    ly = (np.arange(ny) + 0.5) * res
    occ[(2.0 - ly >= 1.5) & (2.0 - ly <= 1.7), :] = True  # map x in [1.5, 1.7]
    return OccupancyGrid(occ, res, Pose2D(2.0, -3.0, math.pi / 2)).distance


@pytest.mark.parametrize("source", ["field", "scan", "rotated map"])
def test_stops_before_a_wall_it_is_driven_at(source):
    wall = (1.5, -3.0, 1.7, 3.0)  # spans the whole map: no way around
    field = {"field": world([wall]).distance, "rotated map": rotated_wall_field()}.get(source)
    points = box_outline(*wall) if source == "scan" else None
    poses, twists, results = drive(controller(), (4.0, 0.0), 120, velocity=Twist2D(0.5, 0, 0),
                                   field=field, points=points, limits=LIMITS)
    p = xy(poses)
    assert (wall[0] - p[:, 0]).min() > R_FP  # the footprint never touched the wall
    assert abs(p[-1, 0] - p[-2, 0]) / DT < 0.02  # no more speed towards it (it may slide along)
    assert p[-1, 0] > wall[0] - R_FP - 0.6  # it did drive up to it (to about stob_cap_m)


def test_eq12_stops_in_time_even_with_a_horizon_shorter_than_braking():
    # 0.15 s of rollout at 0.5 m/s looks 7.5 cm ahead; braking from 0.5 m/s at 1 m/s^2 needs 12.5 cm.
    # The base brakes at its acceleration limits, so a stop decided too late ends in the wall.
    ctrl = controller(DWAParams(sim_time_s=0.15, sim_dt_s=0.05))
    field = world([(1.5, -3.0, 1.7, 3.0)]).distance
    poses, twists, results = drive(ctrl, (4.0, 0.0), 120, velocity=Twist2D(0.5, 0, 0), field=field,
                                   limits=LIMITS)
    p = xy(poses)
    # within 5 mm of the footprint at worst (the rollout samples are 2.5 cm apart at 0.5 m/s);
    # without eq. 12 the footprint ends 6 cm deep in the wall
    assert (1.5 - p[:, 0]).min() > R_FP - 0.005
    assert any(r.stats["eq12_violations"] > 0 for r in results)
    assert abs(p[-1, 0] - p[-2, 0]) / DT < 0.02


@pytest.mark.parametrize("source", ["field", "scan"])
def test_goes_around_a_single_box(source):
    box = (1.3, -0.25, 1.8, 0.25)
    field = world([box]).distance if source == "field" else None
    points = box_outline(*box) if source == "scan" else None
    poses, _, results = drive(controller(), (3.2, 0.0), 400, field=field, points=points, stop_within=0.1)
    p = xy(poses)
    assert np.linalg.norm(p[-1] - [3.2, 0.0]) < 0.1, "did not reach the goal behind the box"
    clearance = world([box]).distance.distance_at(p)
    assert clearance.min() > R_FP
    assert all(r.ok for r in results)


def _min_clearance_along(beta):
    box = (1.4, 0.15, 1.9, 0.65)  # beside the straight line to the goal
    g = world([box])
    ctrl = controller(DWAParams(beta_stob=beta))
    poses, _, _ = drive(ctrl, (3.5, 0.0), 300, field=g.distance, stop_within=0.1)
    p = xy(poses)
    assert np.linalg.norm(p[-1] - [3.5, 0.0]) < 0.1
    return float(g.distance.distance_at(p).min())


def test_higher_beta_keeps_more_clearance():
    low, high = _min_clearance_along(0.05), _min_clearance_along(3.0)
    assert low > R_FP and high > low + 0.1, (low, high)


def _chosen_terms(obstacle: bool, **weights):
    """One cycle in a scene where goal alignment, clearance and progress pull apart."""
    ctrl = controller(DWAParams(**weights))
    if obstacle:  # a post just right of the straight line to the goal
        field = world([(0.6, -0.45, 0.8, -0.25)]).distance
        res = ctrl.compute(Pose2D(), Twist2D(0.3, 0.0, 0.0), (3.0, 0.0), static_field=field)
    else:  # cruising, the goal off to the left: turning in costs progress
        res = ctrl.compute(Pose2D(), Twist2D(0.5, 0.0, 0.0), (3.0, 1.2))
    assert res.ok
    return {k: float(v[res.best_index]) for k, v in res.terms.as_dict().items()}


def test_sign_convention_higher_weight_prefers_more_of_its_term():
    lo, hi = _chosen_terms(False, alpha_head=0.05), _chosen_terms(False, alpha_head=5.0)
    assert hi["head_dev_rad"] < lo["head_dev_rad"]
    lo, hi = _chosen_terms(True, beta_stob=0.05), _chosen_terms(True, beta_stob=5.0)
    assert hi["stob_m"] > lo["stob_m"]
    lo, hi = _chosen_terms(True, gamma_velo=0.0), _chosen_terms(True, gamma_velo=5.0)
    assert hi["velo_mps"] > lo["velo_mps"]


def test_scores_are_the_normalised_weighted_terms_and_the_best_maximises_them():
    res = controller().compute(Pose2D(), Twist2D(0.2, 0, 0), (3.0, 1.0),
                               static_field=world([(1.0, 0.2, 1.3, 0.6)]).distance)
    s = res.scores
    total = s.head + s.stob + s.dyob + s.velo
    np.testing.assert_allclose(s.total[res.admissible], total[res.admissible])
    assert res.best_index == int(np.argmax(s.total))
    # each term sums to its weight over the admissible candidates (eqs. 14-17 with sigma = 1)
    assert s.head[res.admissible].sum() == pytest.approx(0.7)
    assert s.stob[res.admissible].sum() == pytest.approx(0.7)


def test_eqs_14_to_17_normalise_over_the_admissible_candidates_only():
    # at 0.5 m/s, a wall 0.7 m ahead rules out 40 % of the window: the sums must leave those out
    field = world([(0.9, -3.0, 1.1, 3.0)]).distance
    obstacles = [(0.6, 0.8, 0.0, -0.3, 0.2)]
    p = DWAParams()
    res = controller(p).compute(Pose2D(), Twist2D(0.5, 0.0, 0.0), (3.0, 0.5), static_field=field,
                                dynamic_obstacles=obstacles)
    adm = res.admissible
    assert res.ok and 0 < adm.sum() < 0.7 * len(adm)  # this scene can tell the two apart:
    assert res.terms.velo_mps[~adm].sum() > 1.0  # the fast, ruled-out candidates progress most
    for key, term, weight in (("stob", "stob_m", p.beta_stob), ("dyob", "dyob_m", p.delta_dyob),
                              ("velo", "velo_mps", p.gamma_velo)):
        raw = getattr(res.terms, term)
        total = raw[adm].sum()
        expected = p.sigma * weight * raw[adm] / total if total > 0 else np.zeros(adm.sum())
        np.testing.assert_allclose(getattr(res.scores, key)[adm], expected, rtol=1e-9, err_msg=key)
    assert res.scores.head[adm].sum() == pytest.approx(p.sigma * p.alpha_head)


def test_no_admissible_trajectory_commands_a_stop():
    # 0.5 m/s with a wall 6 cm beyond the footprint: every reachable velocity hits it
    field = world([(0.25, -3.0, 0.4, 3.0)]).distance
    res = controller().compute(Pose2D(), Twist2D(0.5, 0, 0), (3.0, 0.0), static_field=field)
    assert not res.ok and res.reason == NO_ADMISSIBLE
    assert res.twist.is_zero() and res.best_index == -1
    assert not res.admissible.any()
    assert np.isneginf(res.scores.total).all()


def test_backs_out_when_it_starts_inside_the_footprint_margin():
    field = world([(0.3, -3.0, 0.5, 3.0)]).distance  # wall face 0.3 m ahead: 0.12 m < footprint
    ctrl = controller()
    pose, vel = Pose2D(0.17, 0.0), Twist2D()
    res = ctrl.compute(pose, vel, (-2.0, 0.0), static_field=field)
    assert res.ok and "backing out" in res.reason
    assert res.twist.vx < 0
    poses, _, _ = drive(ctrl, (-1.0, 0.0), 40, pose=pose, field=field)
    assert field.distance_at(xy(poses)).min() >= field.distance_at(np.array([[0.17, 0.0]]))[0] - 1e-6


# -- holonomic vs differential ----------------------------------------------------------------

def test_a_holonomic_base_strafes_when_strafing_is_best():
    goal = (0.0, 1.5)  # straight to the left
    poses, twists, _ = drive(controller(), goal, 200, stop_within=0.05)
    p = xy(poses)
    assert np.linalg.norm(p[-1] - goal) < 0.05
    assert np.abs(p[:, 0]).max() < 0.01  # a straight sideways line
    first = np.array([t.as_array() for t in twists[1:11]])
    assert (first[:, 1] > 0).all() and (np.abs(first[:, 0]) < first[:, 1]).all()
    # a differential base with the same goal cannot: it turns and arcs
    dposes, dtwists, _ = drive(controller(kin=DIFF), goal, 200, stop_within=0.05)
    assert all(t.vy == 0 for t in dtwists)
    assert np.abs(xy(dposes)[:, 0]).max() > 0.1


def test_differential_turns_in_place_towards_a_goal_behind_it():
    poses, twists, results = drive(controller(kin=DIFF), (-2.0, 0.0), 60)
    assert all(t.vy == 0 for t in twists)
    assert abs(poses[-1].yaw) > 1.0  # it has turned round
    assert abs(twists[3].wz) > abs(twists[3].vx)


# -- dynamic obstacles -----------------------------------------------------------------------

def _crossing(t):
    """A 0.2 m disc crossing the robot's straight path at x = 2 m just when the robot gets there."""
    return [(2.0, -2.2 + 0.55 * t, 0.0, 0.55, 0.2)]


def gaps_to_obstacle(poses, obstacles):
    gaps = []
    for i, p in enumerate(poses[:-1]):
        ox, oy, _, _, r = obstacles(i * DT)[0]
        gaps.append(math.hypot(p.x - ox, p.y - oy) - r - R_FP)
    return np.array(gaps)


def test_crossing_dynamic_obstacle_is_kept_clear_of_where_it_will_be():
    ctrl = controller()
    poses, _, results = drive(ctrl, (4.0, 0.0), 240, obstacles=_crossing, stop_within=0.1)
    assert np.linalg.norm(xy(poses)[-1] - [4.0, 0.0]) < 0.1
    assert gaps_to_obstacle(poses, _crossing).min() > 0
    # every chosen rollout kept clear of the obstacle's predicted positions
    for i, r in enumerate(results):
        ox, oy, vx, vy, rad = _crossing(i * DT)[0]
        traj = r.best_trajectory
        pred = np.column_stack([ox + vx * r.times, oy + vy * r.times])
        assert (np.linalg.norm(traj[:, :2] - pred, axis=1) > rad + R_FP).all()
    # the same run blind to the obstacle would have hit it: the test can fail
    blind, _, _ = drive(ctrl, (4.0, 0.0), 240, stop_within=0.1)
    assert gaps_to_obstacle(blind, _crossing).min() < 0


# -- input handling --------------------------------------------------------------------------

def test_invalid_scan_ranges_are_dropped_by_the_helper():
    ranges = np.array([1.0, np.nan, np.inf, 0.0, 20.0, 0.05, 2.0, -1.0])
    angles = np.linspace(-1, 1, len(ranges))
    scan = LaserScan(0.0, angles, ranges, np.zeros(len(ranges)), range_min=0.15, range_max=12.0,
                     mount=Pose2D(0.1, 0.0, 0.0))
    pts = scan_points_map(scan, Pose2D(1.0, 2.0, math.pi / 2))
    assert pts.shape == (2, 2) and np.isfinite(pts).all()
    # beam 0: 1 m at angle -1 rad from a laser 0.1 m ahead of a robot at (1, 2) facing +y
    bx, by = 0.1 + math.cos(-1.0), math.sin(-1.0)
    np.testing.assert_allclose(pts[0], [1.0 - by, 2.0 + bx])


def test_non_finite_points_are_dropped_and_counted_and_empty_scans_are_valid():
    ctrl = controller()
    wall = box_outline(1.0, -1.0, 1.1, 1.0)
    dirty = np.concatenate([wall, [[np.nan, 0.0], [np.inf, 1.0], [0.5, -np.inf]]])
    clean = ctrl.compute(Pose2D(), Twist2D(0.3, 0, 0), (3.0, 0.0), scan_points_xy=wall)
    res = ctrl.compute(Pose2D(), Twist2D(0.3, 0, 0), (3.0, 0.0), scan_points_xy=dirty)
    assert res.stats["dropped_points"] == 3
    assert res.twist == clean.twist
    np.testing.assert_allclose(res.scores.total, clean.scores.total)
    free = ctrl.compute(Pose2D(), Twist2D(0.3, 0, 0), (3.0, 0.0))
    for empty in (np.zeros((0, 2)), [], None):
        r = ctrl.compute(Pose2D(), Twist2D(0.3, 0, 0), (3.0, 0.0), scan_points_xy=empty)
        assert r.ok and r.twist == free.twist


def test_bad_obstacles_and_bad_goal_do_not_crash():
    ctrl = controller()
    res = ctrl.compute(Pose2D(), Twist2D(), (2.0, 0.0),
                       dynamic_obstacles=[(np.nan, 0, 0, 0, 0.2), (1.0, 5.0, 0, 0, -1.0)])
    assert res.ok and res.stats["dropped_obstacles"] == 2
    res = ctrl.compute(Pose2D(), Twist2D(), (np.nan, 0.0))
    assert not res.ok and res.twist.is_zero() and "local goal" in res.reason
    with pytest.raises(ValueError, match="shape"):
        ctrl.compute(Pose2D(), Twist2D(), (2.0, 0.0), scan_points_xy=np.zeros((4, 3)))


def test_tracks_are_accepted_as_dynamic_obstacles():
    @dataclasses.dataclass
    class Track:  # the shape of perception's tracks
        position: tuple
        velocity: tuple
        radius: float

    ctrl = controller()
    rows = [(1.0, 0.3, 0.0, -0.2, 0.2)]
    a = ctrl.compute(Pose2D(), Twist2D(0.3, 0, 0), (3.0, 0.0), dynamic_obstacles=rows)
    b = ctrl.compute(Pose2D(), Twist2D(0.3, 0, 0), (3.0, 0.0),
                     dynamic_obstacles=[Track((1.0, 0.3), (0.0, -0.2), 0.2)])
    assert a.stats["relevant_obstacles"] == 1 and a.twist == b.twist
    np.testing.assert_allclose(a.scores.total, b.scores.total)


def test_trajectories_are_the_exact_rollouts_of_each_candidate():
    ctrl = controller()
    pose = Pose2D(1.0, -0.5, 2.5)
    res = ctrl.compute(pose, Twist2D(0.2, -0.1, 0.5), (0.0, 1.0))
    k, t = len(res.candidates), len(res.times)
    assert res.trajectories.shape == (k, t, 3) and t == 20
    for i in (0, res.best_index, k - 1):
        tw = Twist2D(*res.candidates[i])
        for j in (0, t - 1):
            q = integrate_twist(pose, tw, res.times[j])
            np.testing.assert_allclose(res.trajectories[i, j], [q.x, q.y, q.yaw], atol=1e-9)
