"""Standing objects the map does not know: never a moving track, and seen even right beside a wall.

Synthetic 720-beam, 10 Hz scans with 1 % range noise and a pose estimate a few cm / tenths of a
degree off; the layouts are generated here (not the bundled scenarios), so the thresholds are not
fitted to one case.
"""

import math

import numpy as np
import pytest

from robotnav.core.types import Pose2D, Twist2D
from robotnav.perception.params import PerceptionParams
from robotnav.perception.perception import Perception
from robotnav.sim import scene as sim
from tests.test_perception_tracking import PoseNoise, _drive

# a 10 m x 8 m room with two mapped blocks the robot's view slips past
_BLOCKS = ((3.0, 3.6, 1.0, 0.3), (6.5, 5.0, 0.3, 1.0))


def _box_layout(seed: int, path_xy: np.ndarray, n: int = 4):
    """``n`` boxes of 0.3-0.9 m x 0.3-0.6 m, clear of the mapped blocks and 0.6 m clear of the
    robot's path; some of them close to the walls."""
    rng = np.random.default_rng(1000 + seed)
    boxes = []
    while len(boxes) < n:
        sx, sy = rng.uniform(0.3, 0.9), rng.uniform(0.3, 0.6)
        if rng.random() < 0.5:
            sx, sy = sy, sx
        cx, cy = rng.uniform(0.4 + sx / 2, 9.6 - sx / 2), rng.uniform(0.4 + sy / 2, 7.6 - sy / 2)
        half = math.hypot(sx, sy) / 2
        if np.min(np.hypot(path_xy[:, 0] - cx, path_xy[:, 1] - cy)) < 0.6 + half:
            continue
        if any(abs(cx - bx) < (sx + bsx) / 2 + 0.3 and abs(cy - by) < (sy + bsy) / 2 + 0.3
               for bx, by, bsx, bsy in _BLOCKS + tuple(boxes)):
            continue
        boxes.append((cx, cy, sx, sy))
    return boxes


@pytest.mark.parametrize("seed,start,twist", [
    (0, Pose2D(1.0, 1.0, 0.5), Twist2D(0.5, 0.0, 0.12)),
    (1, Pose2D(9.0, 1.0, 2.6), Twist2D(0.45, 0.0, 0.0)),
    (2, Pose2D(1.0, 7.0, -0.2), Twist2D(0.5, -0.1, -0.03)),
])
def test_standing_boxes_never_become_moving_tracks(seed, start, twist):
    """The robot drives past boxes that come out from behind the blocks, change faces as it passes
    and split when partly hidden: none of it is motion."""
    from robotnav.control.kinematics import integrate_twist

    n = 140
    path, pose = [], start
    for _ in range(n):
        path.append((pose.x, pose.y))
        pose = integrate_twist(pose, twist, 0.1)
    path_xy = np.array(path)
    assert np.all((path_xy > 0.5) & (path_xy < (9.5, 7.5))), "the robot must stay in the room"
    boxes = _box_layout(seed, path_xy)
    static = sim.room(boxes=_BLOCKS)
    world = sim.Scene(static, [sim.box(*b) for b in boxes])
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    rng = np.random.default_rng(seed)
    noise = PoseNoise(rng, 0.01, 0.3, 0.005, 0.1)  # ~5x the simulator's localisation error
    tracked = 0
    for k, (t, _, _) in enumerate(_drive(perc, world, n, start, twist, rng, noise)):
        moving = perc.moving_tracks(t)
        assert moving == [], f"layout {boxes}: a moving track at scan {k}: {moving}"
        tracked += sum(tr.confirmed for tr in perc.tracks())
    assert tracked > n  # the boxes were seen and tracked (as static): this test can fail


_WALL_Y = 0.1   # the room's south wall surface


@pytest.mark.parametrize("gap,shape,view", [
    (0.15, "person", "along"), (0.2, "person", "far along"), (0.175, "person", "oblique"),
    (0.15, "box", "along"), (0.2, "box", "far along"), (0.175, "box", "oblique"),
])
def test_an_object_close_to_a_wall_is_not_part_of_it(gap, shape, view):
    """A person (r 0.2 m) or a box (0.5 m x 0.4 m) standing 0.15-0.2 m off a mapped wall: its points
    and the wall's are close enough to link, and its flank nearest the wall is explained by the map,
    yet it is a cluster of its own in nearly every scan."""
    static = sim.room()
    cy = _WALL_Y + gap + 0.2
    obj = sim.post(5.0, cy, 0.2) if shape == "person" else sim.box(5.0, cy, 0.5, 0.4)
    pose = {"along": Pose2D(1.5, 0.9, 0.0), "far along": Pose2D(9.0, 1.0, math.pi),
            "oblique": Pose2D(3.0, 2.0, -0.6)}[view]
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    rng = np.random.default_rng(7)
    noise = PoseNoise(rng, 0.01, 0.5, 0.005, 0.2)
    seen = 0
    for t, _, out in _drive(perc, sim.Scene(static, [obj]), 15, pose, Twist2D(), rng, noise):
        seen += any(np.hypot(c.centre[0] - 5.0, c.centre[1] - cy) < 0.3 for c in out.clusters)
        assert perc.moving_tracks(t) == []
    assert seen >= 13, f"a cluster in {seen} of 15 scans"


def test_a_walker_close_to_a_wall_is_tracked():
    """Walking along a wall 0.17 m off it, toward the robot: a moving track with its velocity."""
    static = sim.room()
    walker = sim.walker(8.0, _WALL_Y + 0.17 + 0.2, -0.7, 0.0, 0.2)
    perc = Perception(PerceptionParams(), static, footprint_radius_m=0.25)
    rng = np.random.default_rng(3)
    good = 0
    for t, _, _ in _drive(perc, sim.Scene(static, obstacles=[walker]), 30, Pose2D(2.0, 1.2, 0.0),
                          Twist2D(), rng, PoseNoise(rng, 0.01, 0.5, 0.005, 0.2)):
        tracks = perc.moving_tracks(t)
        if len(tracks) == 1 and np.linalg.norm(tracks[0].velocity - (-0.7, 0.0)) < 0.2 \
                and np.linalg.norm(tracks[0].position - walker.position(t)) < 0.15:
            good += 1
    assert good >= 20, f"tracked right in {good} of 30 scans"


def test_a_cluster_next_to_a_closer_return_two_and_a_half_beams_away_is_clipped():
    """An object coming out from behind a nearer corner, one beam between them dropped out and the
    revolution's de-skew widening the gap a little (1.3 degrees at 0.5 degree beams, as measured in
    the simulator): the object is still seen as partly hidden."""
    from robotnav.perception.clusters import find_clusters

    inc = math.radians(0.5)
    obj = np.radians(np.arange(120.0, 124.51, 0.5))           # 10 beams on the object at 2.6 m
    occ = np.radians(np.arange(125.8, 140.0, 0.5))            # the corner, 0.8 m away
    b = np.concatenate([obj, occ])
    r = np.concatenate([np.full(obj.size, 2.6), np.full(occ.size, 0.8)])
    pts = np.column_stack([r * np.cos(b), r * np.sin(b)])
    unexplained = np.arange(b.size) < obj.size
    res = find_clusters(pts, unexplained, np.zeros(2), inc, 0.15, 3)
    assert len(res.clusters) == 1 and res.clusters[0].clipped
    # and without the corner it is not
    alone = find_clusters(pts[:obj.size], unexplained[:obj.size], np.zeros(2), inc, 0.15, 3)
    assert len(alone.clusters) == 1 and not alone.clusters[0].clipped


def test_a_part_seen_of_a_standing_box_does_not_move_its_track():
    """Some scans see only part of a tracked box (the rest hidden or explained by the map): its
    centre is 0.16 m off. That is no evidence of motion: the track stays below the moving speed
    (0.25 m/s without the rule), no moving track."""
    from robotnav.perception.clusters import Cluster
    from robotnav.perception.tracking import Tracker

    def seen(x, radius):
        return Cluster(centre=np.array([x, 2.0]), radius=radius, count=30, centroid=np.array([x, 2.0]),
                       range_m=3.0, los=np.array([1.0, 0.0]))

    tracker = Tracker(PerceptionParams())
    rng = np.random.default_rng(0)
    for k in range(30):
        part = {10: 2.16, 18: 2.16, 26: 2.16}.get(k)
        c = seen(part, 0.12) if part else seen(2.0 + rng.normal(0.0, 0.02), 0.25)
        tracker.update(0.1 * k, [c])
        (tr,) = tracker.tracks()
        assert tr.speed_mps < PerceptionParams().moving_speed_mps and not tr.moving, f"scan {k}: {tr}"
