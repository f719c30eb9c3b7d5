"""The simulator's cheaper paths give the very numbers of the plain ones, to the last bit.

The physics step, the lidar's revolution cast in one pass, the clock's batch of steps and the
recorder's single cast were made cheaper without changing a result: these tests hold them to
that (a simulated run is compared against its earlier self with exact equality).
"""

import hashlib

import numpy as np

from drivers.base import DriverDeps
from drivers.lidar.sim import SimLidar
from robotnav.core.clock import SimClock
from robotnav.core.types import Pose2D
from robotnav.maps.generate import Canvas
from robotnav.sim.obstacles import Obstacle
from robotnav.sim.params import SimParams
from robotnav.sim.realtime import WorldClock
from robotnav.sim.recorder import Recorder
from robotnav.sim.world import RobotSpec, World

SPEC = RobotSpec(0.18, "mecanum", 0.0485, 0.095, 0.105, 30.0, 1320)
# the step-by-step digest of _drive() as World.step computed it before it was made cheaper
# (commit 91950cb: per-wheel min/max clamps, a history row written to an array every step)
DIGEST_BEFORE = "c955e8f0bc9b84e48d703481eaa636d5a123ec848e6dfa6fcd7ea81e5232dc93"


def _world(seed: int = 3, slip: float = 0.05) -> World:
    grid = Canvas(6.0, 4.0, 0.05).border(0.1).grid()
    walker = Obstacle("circle", np.array([[4.5, 3.5], [4.5, 0.5]]), radius_m=0.2, speed_mps=0.8,
                      mode="pingpong")
    box = Obstacle("box", np.array([[1.0, 0.6], [3.0, 0.6]]), half_x_m=0.2, half_y_m=0.15,
                   speed_mps=0.5, mode="pingpong")
    return World(grid, SPEC, Pose2D(1.0, 2.0, 0.3), obstacles=[walker, box],
                 params=SimParams(wheel_slip_std=slip), rng=np.random.default_rng(seed))


def _drive(w: World) -> tuple[str, int]:
    """900 steps through saturation, slip, a wall collision and three off-grid steps."""
    cmds = [[12.0, 9.0, 12.0, 9.0], [20.0, -20.0, -20.0, 20.0], [-5.0, 5.0, -5.0, 5.0], [30.0] * 4,
            [40.0, 35.0, -3.0, 0.0]]
    rows = []
    for k in range(900):
        if k % 60 == 0:
            w.set_wheel_command(cmds[(k // 60) % len(cmds)])
        w.step(0.004 if k in (400, 401, 650) else None)
        rows.append(repr((w.recent_states(1)[0], w.encoder_counts(), w.wheel_angles_rad(), w.clearance_m,
                          w.min_clearance_m, w.in_contact, w.t)))
    rows.append(repr([c.as_dict() for c in w.collisions]))
    return hashlib.sha256("\n".join(rows).encode()).hexdigest(), len(w.collisions)


def test_physics_steps_reproduce_the_earlier_trajectory_bit_for_bit():
    digest, collisions = _drive(_world())
    assert collisions == 1  # the run does reach the refusal path
    assert digest == DIGEST_BEFORE


def test_a_batch_of_steps_is_the_same_as_single_steps_and_the_clock_reads_each_steps_time():
    single, batched = _world(), _world()
    seen: list[tuple[float, float]] = []
    clock = SimClock()
    batched.add_step_hook(lambda t: seen.append((t, clock.now())))
    wc = WorldClock(batched, clock)
    for cmd, until in (([10.0] * 4, 0.37), ([15.0, -15.0, -15.0, 15.0], 0.8), ([0.0] * 4, 1.25)):
        single.set_wheel_command(cmd)
        batched.set_wheel_command(cmd)
        while single.t < until - 1e-9:
            single.step()
        wc.sleep_until(until)
    assert batched.steps == single.steps == 125
    assert batched.recent_states(125) == single.recent_states(125)
    assert batched.wheel_angles_rad() == single.wheel_angles_rad()
    # a hook (a simulated driver publishing) sees the clock at its own step's time
    assert [c for _, c in seen] == [t for t, _ in seen]
    assert seen[0][0] == batched.dt_s and len(seen) == 125


def _scans(cast_chunk: int | None) -> list[np.ndarray]:
    w = _world(seed=5, slip=0.02)
    clock = SimClock()
    lidar = SimLidar(SimLidar.Params(beams=360, dropout_prob=0.0),
                     DriverDeps(clock, world=w, rng=np.random.default_rng(9)), cast_chunk=cast_chunk)
    out: list[np.ndarray] = []
    w.set_wheel_command([14.0, -10.0, 14.0, -10.0])  # skewed scans: turning and moving
    with lidar:
        wc = WorldClock(w, clock)
        for k in range(1, 31):
            wc.sleep_until(0.05 * k)
            s = lidar.latest_scan()
            if s is not None and (not out or s.stamp != out[-1][0]):
                out.append(np.concatenate([[s.stamp], s.ranges]))
    return out


def test_a_revolution_cast_in_one_pass_equals_one_cast_in_fifths_and_beam_by_beam():
    whole, fifths, beams = _scans(None), _scans(72), _scans(1)
    assert len(whole) == 15  # a revolution every 0.1 s over 1.5 s, stamped at its start
    for a, b, c in zip(whole, fifths, beams, strict=True):
        assert np.array_equal(a, b, equal_nan=True) and np.array_equal(a, c, equal_nan=True)


class _Tracks:
    current_tracks: list = []


def test_recorder_finds_the_visible_movers_as_three_casts_per_obstacle_do():
    grid = Canvas(8.0, 6.0, 0.05).border(0.1).box(4.0, 3.0, 0.4, 2.0).grid()  # a wall in the middle
    movers = [Obstacle("circle", np.array([[6.0, 3.0], [6.0, 5.0]]), radius_m=0.25, speed_mps=0.5,
                       mode="pingpong"),  # behind the wall
              Obstacle("circle", np.array([[2.0, 5.0], [3.0, 5.0]]), radius_m=0.2, speed_mps=0.6,
                       mode="pingpong"),  # in plain view
              Obstacle("box", np.array([[6.5, 0.8], [6.5, 1.4]]), half_x_m=0.3, half_y_m=0.2,
                       speed_mps=0.4, mode="pingpong"),  # in view past the wall's end
              Obstacle("circle", np.array([[1.0, 1.0]]), radius_m=0.2)]  # visible but standing
    w = World(grid, SPEC, Pose2D(1.5, 3.0, 0.0), obstacles=movers, params=SimParams(wheel_slip_std=0.0))
    rec = Recorder(w, (7.0, 5.0), 0.1)
    for k in range(40):
        w.step()
        rec.on_cycle(w.t, _Tracks)
        states = w.obstacle_states(w.t)
        p = w.pose
        dx, dy = states[:, 0] - p.x, states[:, 1] - p.y
        dist, bearing = np.hypot(dx, dy), np.arctan2(dy, dx)
        radii = rec._radii
        half = 0.8 * np.arcsin(np.clip(radii / np.maximum(dist, 1e-9), 0.0, 1.0))
        visible = np.zeros(len(states), dtype=bool)
        for s in (-1.0, 0.0, 1.0):  # one cast per ray direction: the plain form
            visible |= w.caster.cast(np.array([p.x, p.y]), bearing + s * half, 12.0) > dist - radii
        keep = visible & (np.hypot(states[:, 2], states[:, 3]) > 0.05)
        expected = np.column_stack([states[keep], radii[keep]])
        assert np.array_equal(rec.truth_moving[-1], expected)
        if k == 0:
            assert keep.tolist() == [False, True, True, False]
