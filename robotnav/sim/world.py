"""The simulated world: a static map, obstacles absent from the map, moving obstacles, the robot.

Truth lives here and only here. The robot's map (what the stack is given) is ``static_map``; the
world's own occupancy adds ``static_additions`` (boxes put down after mapping). Moving obstacles
are analytic (:mod:`robotnav.sim.obstacles`).

Physics, once per ``step(dt)`` (plain floats: a step costs under ten microseconds here;
:meth:`World.advance` runs a batch of them, as :class:`robotnav.sim.realtime.WorldClock` does):
wheel command -> saturation at the wheel speed limit -> first-order motor lag -> wheel
acceleration saturation -> wheel-ground slip (a Gauss-Markov ratio per wheel) -> mecanum forward
kinematics (:mod:`robotnav.control.kinematics`) -> exact arc integration of the pose.
Encoders count wheel rotation (not ground motion), quantised to counts per revolution.

Collisions: a step that would bring the true footprint into contact with anything (static map,
static additions, moving obstacles, the outside of the map) is refused: the robot stops where
it is, the wheels stall, and a :class:`CollisionEvent` records the time, the place and what was
hit. A moving obstacle that runs into the robot is a collision too. Clearance is measured from
the footprint's edge to the nearest surface (a blocked cell's edge, or a shape's edge).

The simulated drivers do their work in step hooks (``add_step_hook``), as a real driver's reader
thread does beside the control loop: the motor firmware, the IMU's samples and the lidar's beams
are produced as the physics steps pass, from the true state and the pose history.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import numpy as np

from robotnav.control.kinematics import body_arc, kinematics_for
from robotnav.core.types import Pose2D, wrap_angle
from robotnav.maps.grid import OccupancyGrid
from robotnav.sim.obstacles import Obstacle
from robotnav.sim.params import SimParams
from robotnav.sim.scene import Scene

TWO_PI = 2.0 * math.pi
CONTACT_RELEASE_M = 0.02


@dataclasses.dataclass(frozen=True)
class RobotSpec:
    """The physical robot: footprint, drive, wheel and encoder properties."""

    footprint_radius_m: float
    drive: str
    wheel_radius_m: float
    lx_m: float
    ly_m: float
    max_wheel_speed_radps: float
    encoder_counts_per_rev: int

    @classmethod
    def from_config(cls, cfg) -> RobotSpec:
        """The robot as it really is: the config's geometry, where ``sim.truth`` does not say
        otherwise (the stack keeps believing the config)."""
        g = cfg.geometry
        sim = getattr(cfg, "sim", None)
        truth = sim.truth if sim is not None else None
        r, lx, ly = g.wheel_radius_m, g.lx_m, g.ly_m
        if truth is not None:
            r, lx, ly = truth.pick("wheel_radius_m", r), truth.pick("lx_m", lx), truth.pick("ly_m", ly)
        return cls(g.footprint_radius_m, cfg.drive, r, lx, ly,
                   cfg.limits.max_wheel_speed_radps, g.encoder_counts_per_rev)

    def kinematics(self):
        return kinematics_for(self.drive, self.wheel_radius_m, self.lx_m, self.ly_m)


@dataclasses.dataclass(frozen=True)
class CollisionEvent:
    t_s: float
    x_m: float
    y_m: float
    what: str  # "map", "static_addition N", "obstacle N (circle|box)"

    def as_dict(self) -> dict:
        return {"t_s": round(self.t_s, 6), "x_m": round(self.x_m, 6), "y_m": round(self.y_m, 6),
                "what": self.what}


class World:
    """Truth: the world's geometry, the robot's physical state, collisions, pose history."""

    def __init__(self, static_map: OccupancyGrid, robot: RobotSpec, start: Pose2D, *,
                 static_additions: Sequence[Obstacle] = (), obstacles: Sequence[Obstacle] = (),
                 params: SimParams | None = None, rng: np.random.Generator | None = None,
                 t0: float = 0.0) -> None:
        params = SimParams() if params is None else params
        self.scene = Scene(static_map, static_additions, obstacles)
        self.static_map = static_map
        self.robot = robot
        self.params = params
        self.truth = params.truth  # the sensors' true mounting and errors (the simulated drivers read it)
        self.additions = self.scene.additions
        self.obstacles = self.scene.obstacles
        self.grid = self.scene.grid  # the world's own occupancy (map + additions)
        self.caster = self.scene.caster
        self._res = self.grid.resolution
        self._ox, self._oy = self.grid.origin.x, self.grid.origin.y
        padded = np.pad(self.grid.distance.values, 1, mode="constant", constant_values=0.0)
        self._dist_rows, self._dist_cols = padded.shape
        self._dist = padded.tolist()  # nested lists: scalar lookups every physics step
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self.dt_s = 1.0 / params.physics_rate_hz
        self._t0 = float(t0)
        self._obs = self.obstacles.obstacles
        self._cache_len = 1000
        self._cache_n0 = -10 ** 9
        self._cache: list = []

        kin = robot.kinematics()
        eye = np.eye(4)
        fwd = kin.forward_array(eye)  # column i: twist of a unit speed on wheel i
        self._fwd = [tuple(float(v) for v in fwd[:, k]) for k in range(3)]
        self.kinematics = kin

        # robot state (plain floats)
        self.t = float(t0)
        self._x, self._y, self._yaw = start.x, start.y, start.yaw  # yaw unwrapped
        self._vx = self._vy = self._wz = 0.0
        self._ax = self._ay = 0.0
        self._cmd = [0.0] * 4
        self._w = [0.0] * 4
        self._angle = [0.0] * 4
        self._slip = [0.0] * 4
        self._half = [0.0] * 4  # each wheel's mean speed over the last step (what it turned)
        self._wmax = float(robot.max_wheel_speed_radps)
        self._noise: list[list[float]] = []
        self._noise_i = 0
        self._consts: tuple[float, float, float, float] | None = None
        self.collisions: list[CollisionEvent] = []
        self.in_contact = False
        self.clearance_m = self.clearance_at(self._x, self._y, self.t)
        self.min_clearance_m = self.clearance_m
        self.steps = 0
        self._on_grid = True  # every step so far was one default step: t = t0 + steps * dt
        self._hooks: list[Callable[[float], None]] = []
        self._hist: list[tuple] = []
        self._hist_cap = int(math.ceil(params.pose_history_s * params.physics_rate_hz)) + 2
        self._hist.append((self.t, self._x, self._y, self._yaw, 0.0, 0.0, 0.0, 0.0, 0.0))

    # ---------------------------------------------------------------------------- truth access
    @property
    def pose(self) -> Pose2D:
        return Pose2D(self._x, self._y, self._yaw)

    @property
    def body_twist(self) -> tuple[float, float, float]:
        return self._vx, self._vy, self._wz

    @property
    def wheel_speeds_radps(self) -> list[float]:
        return list(self._w)

    def encoder_counts(self) -> list[int]:
        """Cumulative encoder counts per wheel (WHEEL_ORDER), quantised to counts per revolution."""
        cpr = self.robot.encoder_counts_per_rev
        return [math.floor(a / TWO_PI * cpr) for a in self._angle]

    def wheel_angles_rad(self) -> list[float]:
        return list(self._angle)

    def obstacle_states(self, t: float | None = None) -> np.ndarray:
        """(M, 4) x, y, vx, vy of the moving obstacles."""
        return self.obstacles.states(self.t if t is None else t)

    # ---------------------------------------------------------------------------- commands
    def set_wheel_command(self, wheel_speeds_radps) -> None:
        """What the motor controller drives the wheels at (rad/s, WHEEL_ORDER)."""
        self._cmd = [float(v) for v in wheel_speeds_radps]

    @property
    def wheel_command(self) -> list[float]:
        return list(self._cmd)

    def add_step_hook(self, fn: Callable[[float], None]) -> None:
        """Call ``fn(t)`` after every physics step (simulated firmware: watchdogs, reports)."""
        self._hooks.append(fn)

    def remove_step_hook(self, fn: Callable[[float], None]) -> None:
        if fn in self._hooks:
            self._hooks.remove(fn)

    # ---------------------------------------------------------------------------- geometry
    def static_clearance(self, x: float, y: float) -> float:
        """Distance (m) from a point to the nearest blocked cell's edge (<= 0 inside; outside = 0)."""
        res = self._res
        gx = (x - self._ox) / res + 0.5  # padded float coordinate of cell centres
        gy = (y - self._oy) / res + 0.5
        if not (0.0 <= gx < self._dist_cols - 1 and 0.0 <= gy < self._dist_rows - 1):
            return -0.5 * res
        x0, y0 = int(gx), int(gy)
        tx, ty = gx - x0, gy - y0
        r0, r1 = self._dist[y0], self._dist[y0 + 1]
        v = ((r0[x0] * (1 - tx) + r0[x0 + 1] * tx) * (1 - ty)
             + (r1[x0] * (1 - tx) + r1[x0 + 1] * tx) * ty)
        return v - 0.5 * res

    def clearance_at(self, x: float, y: float, t: float, step_index: int | None = None) -> float:
        """Footprint edge to the nearest surface (static or moving), metres; < 0 = overlap.

        ``step_index``: ``t`` is physics step number ``step_index`` (positions come from a cache).
        """
        c = self.static_clearance(x, y)
        if self._obs:
            if step_index is None:
                c = min(c, self.obstacles.nearest(x, y, t)[0])
            else:
                c = min(c, self._moving_clearance(x, y, step_index))
        return c - self.robot.footprint_radius_m

    def _moving_clearance(self, x: float, y: float, n: int) -> float:
        """Nearest moving-obstacle edge at physics step ``n``, from positions computed in chunks."""
        k = n - self._cache_n0
        if not 0 <= k < self._cache_len:
            self._cache_n0 = n
            times = self._t0 + (n + np.arange(self._cache_len)) * self.dt_s
            # per shape: circle?, radius or half sizes, and its centres at the chunk's steps
            self._cache = [(o.shape == "circle", o.radius_m, o.half_x_m, o.half_y_m,
                            *(c.tolist() for c in o.positions(times))) for o in self._obs]
            k = 0
        best = math.inf
        for circle, radius, hx, hy, xs, ys in self._cache:
            dx, dy = x - xs[k], y - ys[k]
            if circle:
                d = math.sqrt(dx * dx + dy * dy) - radius
            else:
                qx, qy = abs(dx) - hx, abs(dy) - hy
                d = math.hypot(max(qx, 0.0), max(qy, 0.0)) + min(max(qx, qy), 0.0)
            if d < best:
                best = d
        return best

    def _what(self, x: float, y: float, t: float) -> str:
        r = self.robot.footprint_radius_m
        cands = []
        if len(self.obstacles):
            d, i = self.obstacles.nearest(x, y, t)
            cands.append((d, f"obstacle {i} ({self.obstacles.obstacles[i].shape})"))
        for i, a in enumerate(self.additions):
            cands.append((a.signed_distance(x, y, t), f"static_addition {i}"))
        d_map = float(self.static_map.distance.distance_at(np.array([x, y]))) - 0.5 * self._res
        cands.append((d_map, "map"))
        d, what = min(cands, key=lambda c: c[0])
        return what if d - r < 0.02 else "map"

    def scan(self, times: np.ndarray, angles_laser: np.ndarray, mount: Pose2D,
             max_range_m: float) -> np.ndarray:
        """True ranges of beams cast from the laser at the robot's pose at each beam's time.

        One compiled pass (:meth:`Scene.ranges`): the pose at each beam's time from the pose
        history, the static world, and the moving obstacles at that time.
        """
        times = np.asarray(times, dtype=float)
        return self.scene.ranges(self._history_rows(float(times.min()) if times.size else self.t),
                                 times, angles_laser, mount, max_range_m)

    # ---------------------------------------------------------------------------- history
    def history(self, since: float) -> np.ndarray:
        """(K, 9) rows t, x, y, yaw (unwrapped), vx, vy, wz, ax, ay from ``since`` (at least 2)."""
        k = int(math.ceil((self.t - since) * self.params.physics_rate_hz)) + 3
        k = max(2, min(k, len(self._hist)))
        return np.array(self._hist[-k:])

    def _history_rows(self, since: float) -> np.ndarray:
        """(K, 4) t, x, y, yaw: the fewest last history rows reaching back to ``since``."""
        h = self._hist
        k, kmax = 2, len(h)
        while k < kmax and h[-k][0] > since:
            k += 1
        return np.array(h[-min(k, kmax):])[:, :4]

    def recent_states(self, k: int = 2) -> list[tuple]:
        """The last ``k`` history rows (t, x, y, yaw, vx, vy, wz, ax, ay) as tuples of floats."""
        return self._hist[-k:]

    def poses_at(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """True x, y, yaw (wrapped) at ``times`` (within the kept history), interpolated."""
        times = np.asarray(times, dtype=float)
        h = self.history(float(times.min()) if times.size else self.t)
        x = np.interp(times, h[:, 0], h[:, 1])
        y = np.interp(times, h[:, 0], h[:, 2])
        yaw = wrap_angle(np.interp(times, h[:, 0], h[:, 3]))
        return x, y, yaw

    def motion_at(self, times) -> np.ndarray:
        """(N, 6) true body vx, vy, wz, ax, ay and world yaw at ``times`` (for the IMU)."""
        times = np.asarray(times, dtype=float)
        h = self.history(float(times.min()) if times.size else self.t)
        cols = [np.interp(times, h[:, 0], h[:, j]) for j in (4, 5, 6, 7, 8, 3)]
        return np.stack(cols, axis=-1)

    # ---------------------------------------------------------------------------- physics
    def _step_constants(self, dt: float) -> tuple[float, float, float, float]:
        """For a step of ``dt``: wheel speed change limit, motor lag gain, slip AR(1) a and b."""
        if dt == self.dt_s and self._consts is not None:  # the usual step: computed once
            return self._consts
        p = self.params
        gain = 1.0 if p.motor_time_constant_s <= 0 else 1.0 - math.exp(-dt / p.motor_time_constant_s)
        a = math.exp(-dt / p.wheel_slip_corr_s)
        c = (p.max_wheel_accel_radps2 * dt, gain, a, p.wheel_slip_std * math.sqrt(max(0.0, 1.0 - a * a)))
        if dt == self.dt_s:
            self._consts = c
        return c

    def step(self, dt: float | None = None) -> None:
        """Advance the physics by ``dt`` (default: one step at ``physics_rate_hz``).

        Plain floats, no allocation but the history row: the arithmetic of each wheel and of the
        pose is spelled out in a fixed order (the order is the result: a simulated run is
        reproduced to the last bit), and clamps are comparisons rather than ``min``/``max`` calls
        (the same values, signed zeros included)."""
        if dt is None or dt == self.dt_s:
            on_grid = True
            dt = self.dt_s
            consts = self._consts
            if consts is None:
                consts = self._step_constants(dt)
        else:
            on_grid = False
            dt = float(dt)
            consts = self._step_constants(dt)
        dw_max, gain, a, b = consts
        wmax = self._wmax
        lo = -wmax
        ndw = -dw_max
        w, ang, slip, cmd, half = self._w, self._angle, self._slip, self._cmd, self._half
        if b > 0:
            noise = self._noise
            if self._noise_i >= len(noise):
                noise = self._noise = self._rng.standard_normal((1024, 4)).tolist()
                self._noise_i = 0
            row = noise[self._noise_i]
            self._noise_i += 1
        else:
            row = None
        for i in range(4):
            target = cmd[i]
            if target < lo:
                target = lo
            if target > wmax:
                target = wmax
            wi = w[i]
            dw = (target - wi) * gain
            if dw < ndw:
                dw = ndw
            if dw > dw_max:
                dw = dw_max
            wn = wi + dw
            if wn < lo:
                wn = lo
            if wn > wmax:
                wn = wmax
            m = 0.5 * (wi + wn)
            half[i] = m
            ang[i] += m * dt
            if row is not None:
                slip[i] = a * slip[i] + b * row[i]
            w[i] = wn
        g0 = half[0] * (1.0 + slip[0])  # the same mean speed the encoder sees, slipping
        g1 = half[1] * (1.0 + slip[1])
        g2 = half[2] * (1.0 + slip[2])
        g3 = half[3] * (1.0 + slip[3])
        f0, f1, f2 = self._fwd
        vx = f0[0] * g0 + f0[1] * g1 + f0[2] * g2 + f0[3] * g3
        vy = f1[0] * g0 + f1[1] * g1 + f1[2] * g2 + f1[3] * g3
        wz = f2[0] * g0 + f2[1] * g1 + f2[2] * g2 + f2[3] * g3
        th = self._yaw
        bx, by = body_arc(vx, vy, wz, dt)  # exact arc for a constant body twist over dt
        ct, st = math.cos(th), math.sin(th)
        x, y = self._x, self._y
        nx, ny = x + ct * bx - st * by, y + st * bx + ct * by
        n_new = self.steps + 1
        on_grid = on_grid and self._on_grid
        t_new = self._t0 + n_new * dt if on_grid else self.t + dt
        self._on_grid = on_grid
        sidx = n_new if on_grid else None
        c_new = self.clearance_at(nx, ny, t_new, sidx)
        if c_new < 0.0 and (bx != 0.0 or by != 0.0):
            c_here = self.clearance_at(x, y, t_new, sidx)
            refused = c_new < c_here
        else:
            refused = False
        if refused:
            # the body stops where it is, the wheels stall
            for i in range(4):
                ang[i] -= half[i] * dt
                w[i] = 0.0
                slip[i] = 0.0
            vx = vy = wz = 0.0
            clearance = c_here
        else:
            self._x, self._y, self._yaw = nx, ny, th + wz * dt
            clearance = c_new
        # contact lasts until the robot is clear by CONTACT_RELEASE_M (one touch, one event)
        in_contact = self.in_contact
        contact = refused or clearance < 0.0 or (in_contact and clearance < CONTACT_RELEASE_M)
        if contact and not in_contact:
            self.collisions.append(CollisionEvent(t_new, self._x, self._y,
                                                  self._what(nx, ny, t_new)))
        self.in_contact = contact
        ax = (vx - self._vx) / dt - wz * vy
        ay = (vy - self._vy) / dt + wz * vx
        self._ax, self._ay = ax, ay
        self._vx, self._vy, self._wz = vx, vy, wz
        self.t = t_new
        self.clearance_m = clearance
        low = (0.0 if 0.0 < clearance else clearance) if contact else clearance  # min(c, 0)
        if low < self.min_clearance_m:
            self.min_clearance_m = low
        self.steps = n_new
        h = self._hist
        h.append((t_new, self._x, self._y, self._yaw, vx, vy, wz, ax, ay))
        if len(h) > 2 * self._hist_cap:
            del h[: len(h) - self._hist_cap]
        for fn in self._hooks:
            fn(t_new)

    def advance(self, n: int, before_step: Callable[[int], None] | None = None) -> None:
        """``n`` default steps (as ``n`` calls of :meth:`step`); ``before_step(k)`` before the
        ``k``-th of them (k = 1 .. n): the clock that drives the world sets its time there."""
        step = self.step
        if before_step is None:
            for _ in range(n):
                step()
        else:
            for k in range(1, n + 1):
                before_step(k)
                step()
