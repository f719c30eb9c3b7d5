"""Tracking moving obstacles on synthetic 720-beam, 10 Hz scans with 1 % range noise."""

import math

import numpy as np
import pytest

from robotnav.control.kinematics import integrate_twist
from robotnav.core.types import Pose2D, Twist2D
from robotnav.perception.params import PerceptionParams
from robotnav.perception.perception import Perception
from robotnav.perception.scoring import score_tracks
from robotnav.sim import scene as sim
from robotnav.sim.synthetic_scans import scan_from


class PoseNoise:
    """Pose-estimate error: a slowly wandering offset (correlation time 2 s) plus white jitter."""

    def __init__(self, rng, drift_xy_m, drift_yaw_deg, jitter_xy_m=0.0, jitter_yaw_deg=0.0):
        self.rng = rng
        self.sig = np.array([drift_xy_m, drift_xy_m, math.radians(drift_yaw_deg)])
        self.jit = np.array([jitter_xy_m, jitter_xy_m, math.radians(jitter_yaw_deg)])
        self.a = math.exp(-0.1 / 2.0)
        self.e = rng.normal(0.0, self.sig)

    def __call__(self, pose):
        self.e = self.a * self.e + math.sqrt(1 - self.a ** 2) * self.rng.normal(0.0, self.sig)
        n = self.e + self.rng.normal(0.0, self.jit)
        return Pose2D(pose.x + n[0], pose.y + n[1], pose.yaw + n[2])


def _drive(perc, scene, n, pose, twist, rng, noise=None, t0=0.0):
    """Yield (t, true end pose, output) after each scan; the robot follows a constant twist."""
    for k in range(n):
        t = t0 + 0.1 * k
        scan = scan_from(scene, t, pose, twist, rng=rng)
        end = integrate_twist(pose, twist, float(scan.time_offsets[-1]))
        out = perc.update(scan, end if noise is None else noise(end), twist)
        yield t + float(scan.time_offsets[-1]), end, out
        pose = integrate_twist(pose, twist, 0.1)


@pytest.mark.parametrize("v", [(0.0, 0.8), (0.0, -0.5), (-1.2, 0.0), (0.6, 0.6), (0.3, 0.0)])
def test_crossing_obstacle_is_tracked_with_the_right_velocity(v):
    static = sim.room()
    vx, vy = v
    # the obstacle passes (5, 4) at t = 1.5 s, in front of a robot at (2.5, 4)
    circle = sim.walker(5.0 - 1.5 * vx, 4.0 - 1.5 * vy, vx, vy, 0.2)
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    rng = np.random.default_rng(3)
    last = None
    for t, _, _ in _drive(perc, sim.Scene(static, obstacles=[circle]), 25, Pose2D(2.5, 4.0, 0.0), Twist2D(), rng):
        last = t
    tracks = perc.moving_tracks(last)
    assert len(tracks) == 1, tracks
    tr = tracks[0]
    true_v = np.array(v)
    assert tr.confirmed and tr.moving
    assert np.dot(tr.velocity, true_v) > 0                         # right direction
    assert np.linalg.norm(tr.velocity - true_v) < 0.15              # right magnitude
    assert np.linalg.norm(tr.position - circle.position(last)) < 0.10
    assert tr.radius == pytest.approx(0.2, abs=0.06)
    # prediction: constant velocity, growing uncertainty
    ahead = perc.moving_tracks(last + 1.0)[0]
    np.testing.assert_allclose(ahead.position, tr.position + tr.velocity, atol=1e-9)
    assert np.trace(ahead.covariance) > np.trace(tr.covariance)


def test_lab_like_run_meets_the_figures():
    """Robot driving, three obstacles at 0.3 to 1.2 m/s, small pose-estimate error."""
    static = sim.room()
    circles = (sim.walker(4.0, 1.0, 0.0, 0.3, 0.2),
               sim.walker(9.0, 5.5, -1.2, 0.0, 0.25),
               sim.walker(2.0, 7.0, 0.5, -0.5, 0.2))
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    rng = np.random.default_rng(11)
    noise = PoseNoise(rng, 0.01, 0.5, 0.005, 0.2)
    tracks, truth, robot = [], [], []
    for t, end, _ in _drive(perc, sim.Scene(static, obstacles=circles), 70, Pose2D(2.0, 3.0, 0.2), Twist2D(0.3, 0.0, 0.1),
                         rng, noise):
        tracks.append(perc.moving_tracks(t))
        truth.append([(*c.position(t), *c.velocity(t), c.radius_m) for c in circles])
        robot.append((end.x, end.y))
    fig = score_tracks(tracks, truth, robot_xy_per_cycle=robot, speed_range_mps=(0.3, 1.2))
    assert fig["matched_samples"] > 150
    assert fig["track_pos_rmse_m"] <= 0.10
    assert fig["track_vel_rmse_mps"] <= 0.15
    assert fig["false_tracks"] == 0
    assert fig["missed_obstacle_s"] <= 1.5


@pytest.mark.parametrize("seed,twist", [(1, Twist2D(0.5, 0.0, 0.35)), (2, Twist2D(0.3, 0.2, -0.5)),
                                        (3, Twist2D(0.0, 0.0, 1.5))])
def test_walls_never_become_moving_tracks(seed, twist):
    """Driving and turning with a pose estimate a few cm / degrees off (drifting and jittering)."""
    static = sim.room()
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    rng = np.random.default_rng(seed)
    noise = PoseNoise(rng, 0.03, 2.0, 0.01, 0.5)
    moving_cycles = off_map = 0
    for t, _, out in _drive(perc, sim.Scene(static), 200, Pose2D(2.5, 3.0, 0.0), twist, rng, noise):
        moving_cycles += bool(perc.moving_tracks(t))
        off_map += int(np.count_nonzero(static.distance.distance_at(out.points_map) > 0.15))
    assert moving_cycles == 0
    # the pose error did push many wall points off the map: this test can fail
    assert off_map > 2000


def test_a_box_the_map_does_not_know_is_a_static_track():
    static = sim.room()
    world = sim.Scene(static, [sim.box(5.0, 6.0, 0.5, 0.5)])
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    rng = np.random.default_rng(5)
    noise = PoseNoise(rng, 0.02, 1.0, 0.01, 0.3)
    seen_static = 0
    for k, (t, _, _) in enumerate(_drive(perc, world, 150, Pose2D(2.0, 2.0, 0.0),
                                      Twist2D(0.5, 0.0, 0.35), rng, noise)):
        assert perc.moving_tracks(t) == [], f"the box became a moving track at cycle {k}"
        near_box = [tr for tr in perc.tracks()
                    if tr.confirmed and np.hypot(*(tr.position - (5.0, 6.0))) < 0.25]
        seen_static += bool(near_box)
        for tr in near_box:
            assert tr.speed_mps < 0.3
    assert seen_static > 100


def test_an_obstacle_that_stops_turns_static_and_one_that_leaves_is_dropped():
    static = sim.room()
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    rng = np.random.default_rng(8)
    pose = Pose2D(2.0, 4.0, 0.0)
    walker = sim.walker(6.0, 2.0, 0.0, 0.8, 0.2)
    t = [t for t, _, _ in _drive(perc, sim.Scene(static, obstacles=[walker]), 20, pose, Twist2D(), rng)][-1]
    assert len(perc.moving_tracks(t)) == 1
    stopped = sim.post(*walker.position(t + 0.05), 0.2)
    t = [t for t, _, _ in _drive(perc, sim.Scene(static, obstacles=[stopped]), 20, pose, Twist2D(), rng, t0=2.0)][-1]
    assert perc.moving_tracks(t) == []
    assert any(tr.confirmed and np.hypot(*(tr.position - stopped.position(t))) < 0.15 for tr in perc.tracks())
    for _ in _drive(perc, sim.Scene(static), 10, pose, Twist2D(), rng, t0=4.0):
        pass
    assert perc.tracks() == []


def _since_turn_s(walker, t):
    """Time since a back-and-forth walker last turned round."""
    return math.fmod(walker.speed_mps * t, walker.length_m) / walker.speed_mps


def _velocity_before(walker, t, h=1e-4):
    """The walker's velocity just before ``t`` (at the instant of a turn: the way it came)."""
    return (np.array(walker.position(t)) - np.array(walker.position(t - h))) / h


@pytest.mark.parametrize("speed", [1.2, 0.6])
def test_a_walker_who_turns_round_keeps_one_track_that_follows_the_turn(speed):
    """Instant reversals: a constant-velocity filter alone lags them by a second or loses the
    track; with maneuver handling the velocity error is back within bounds a few scans later."""
    static = sim.room()
    walker = sim.pacer((5.0, 2.0), (5.0, 6.0), speed, 0.25)
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    rng = np.random.default_rng(4)
    ids, late = set(), []
    for t, _, _ in _drive(perc, sim.Scene(static, obstacles=[walker]), 160, Pose2D(2.0, 4.0, 0.0), Twist2D(), rng):
        if t < 2.0:
            continue
        tracks = perc.moving_tracks(t)
        assert len(tracks) == 1, f"t {t:.1f}: {len(tracks)} moving tracks"
        ids.add(tracks[0].id)
        assert np.linalg.norm(tracks[0].position - walker.position(t)) < 0.3
        if _since_turn_s(walker, t) >= 0.45:
            late.append(np.linalg.norm(tracks[0].velocity - _velocity_before(walker, t)))
    assert len(ids) == 1                                # never lost at a turn
    assert max(late) < 0.3                              # settled within about 4 scans
    assert math.sqrt(np.mean(np.square(late))) < 0.1


@pytest.mark.parametrize("speed,seed", [(1.2, 4), (1.2, 5), (0.6, 4), (0.6, 5)])
def test_a_walker_who_turns_round_has_the_new_velocity_two_scans_later(speed, seed):
    """A reversal is its own hypothesis (v to -v): the scans that show the turn give the new
    velocity at once, where a jump of unknown size must be measured over several more scans (that
    left 0.28 m/s RMS at 1.2 m/s and 0.76 at 0.6 m/s 0.2-0.3 s after the turn). The first 0.2 s
    are left out: until a scan has seen the walker after its turn nothing can know of it."""
    static = sim.room()
    walker = sim.pacer((5.0, 2.0), (5.0, 6.0), speed, 0.25)
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    rng = np.random.default_rng(seed)
    early = []
    for t, _, _ in _drive(perc, sim.Scene(static, obstacles=[walker]), 160, Pose2D(2.0, 4.0, 0.0), Twist2D(), rng):
        tracks = perc.moving_tracks(t)
        if t >= 2.0 and len(tracks) == 1 and 0.2 <= _since_turn_s(walker, t) < 0.45:
            early.append(np.linalg.norm(tracks[0].velocity - _velocity_before(walker, t)))
    assert len(early) >= 4                              # two turns or more seen
    assert math.sqrt(np.mean(np.square(early))) < 0.15


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_box_going_behind_a_closer_obstacle_stays_static(seed):
    """Driving toward a mapped bench, a trolley 7 m away slips behind it: its visible part shrinks,
    so its centre slides sideways. The cluster is clipped, and the slide makes no moving track."""
    static = sim.room(8.0, 10.0, boxes=((1.6, 3.4, 1.0, 0.3),))
    world = sim.Scene(static, [sim.box(1.0, 8.0, 0.7, 0.4)])
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    rng = np.random.default_rng(seed)
    clipped = seen = 0
    for k, (t, _, out) in enumerate(_drive(perc, world, 30, Pose2D(1.0, 1.0, 0.0),
                                           Twist2D(0.25, 0.35, 0.0), rng)):
        clipped += sum(getattr(c, "clipped", False) for c in out.clusters)
        seen += bool(out.clusters)
        assert perc.moving_tracks(t) == [], f"the trolley became a moving track at scan {k}"
    assert seen >= 5 and clipped >= 2                   # it was seen, and clipped: this can fail


def test_a_walker_beside_a_corridor_wall_is_tracked_from_afar():
    """Seen along the corridor from 4 m, a walker 0.2 m from the wall is where a wall point turned
    by the heading tolerance would be; it stands free along its beams, so it stays unexplained."""
    static = sim.room(width_m=14.0, height_m=1.6)          # free width 1.4 m
    walker = sim.walker(9.0, 1.03, -0.6, 0.0, 0.22)  # 0.22 m from the wall at y = 1.5
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    rng = np.random.default_rng(2)
    tracked = 0
    for t, _, _ in _drive(perc, sim.Scene(static, obstacles=[walker]), 30, Pose2D(4.5, 0.8, 0.0), Twist2D(), rng):
        tracks = perc.moving_tracks(t)
        if t > 1.0:
            tracked += bool(tracks)
        for tr in tracks:
            assert np.linalg.norm(tr.position - walker.position(t)) < 0.15
    assert tracked >= 18                                # of the 20 scans after the first second
