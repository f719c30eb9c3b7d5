"""Synthetic sensor streams for testing and benchmarking the localiser (no simulator needed).

A trajectory gives the true pose and body twist at any times (vectorised). From it this module
makes what the drivers would deliver, each stamped and delivered late by its own latency so the
streams interleave out of order as on the robot:

- ``WheelState`` at ``odom_rate_hz``: the true wheel speeds (mecanum inverse kinematics) times a
  per-wheel slip factor (slowly varying noise), integrated on a 1 ms grid and quantised to whole
  encoder counts (cumulative, signed);
- ``ImuSample`` at ``imu_rate_hz``: gyro z = true yaw rate + a constant bias + white noise
  (optionally a magnetometer with hard/soft iron);
- ``LaserScan`` at ``scan_rate_hz``: each beam cast from the true pose at its own time (so motion
  skews the scan), against the *world* (the map plus unmapped clutter) and moving circles
  (people), with range noise proportional to range and random dropouts.

``run_localizer`` feeds a stream to a Localizer and samples (estimate, truth) at a control rate.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
from typing import Callable, Iterator, Sequence

import numpy as np
from scipy.signal import lfilter

from robotnav.core.types import ImuSample, LaserScan, Pose2D, WheelState, wrap_angle
from robotnav.localization.metrics import localization_metrics
from robotnav.maps.grid import OccupancyGrid

# the simulator's caster: exact to the first blocked square; build once, cast many times
from robotnav.sim.raycast import RayCaster as _RayCaster
from robotnav.sim.raycast import raycast


# trajectories ----------------------------------------------------------------------------------
class EllipsePatrol:
    """Laps of an ellipse at ``speed_mps`` (smooth start from rest), heading along the path with a
    sinusoidal yaw wobble (so a mecanum base also moves sideways)."""

    def __init__(self, center=(5.0, 3.0), a_m: float = 2.4, b_m: float = 2.1, speed_mps: float = 0.3,
                 wobble_rad: float = 0.4, ramp_s: float = 2.0) -> None:
        self.cx, self.cy = center
        self.a, self.b = a_m, b_m
        self.omega = speed_mps / math.sqrt(0.5 * (a_m * a_m + b_m * b_m))  # mean phase rate
        self.wobble = wobble_rad
        self.ramp = ramp_s

    def _phase(self, t):
        t = np.asarray(t, dtype=float)
        tr = self.ramp
        return np.where(t < tr, self.omega * t * t / (2 * tr), self.omega * (t - tr / 2))

    def pose_array(self, t) -> np.ndarray:
        ph = self._phase(np.maximum(np.asarray(t, dtype=float), 0.0)) - math.pi / 2
        x = self.cx + self.a * np.cos(ph)
        y = self.cy + self.b * np.sin(ph)
        heading = np.arctan2(self.b * np.cos(ph), -self.a * np.sin(ph))
        yaw = wrap_angle(heading + self.wobble * np.sin(2.0 * (ph + math.pi / 2)))
        return np.stack([x, y, yaw], axis=-1)

    def twist_array(self, t) -> np.ndarray:
        return _twist_by_difference(self.pose_array, t)

    @property
    def start(self) -> Pose2D:
        return Pose2D(*self.pose_array(0.0))


class TwistProfile:
    """A fixed body-twist direction scaled by a trapezoidal speed profile from rest to rest:
    ramp up over ``ramp_s``, cruise, ramp down, then stand still. The path is exact."""

    def __init__(self, start: Pose2D, twist: tuple[float, float, float], ramp_s: float,
                 cruise_s: float) -> None:
        self.start = start
        self.dir = np.asarray(twist, dtype=float)
        self.ramp, self.cruise = ramp_s, cruise_s

    def _s(self, t):  # integral of the speed scale (0 → 1 → 0)
        t = np.clip(np.asarray(t, dtype=float), 0.0, 2 * self.ramp + self.cruise)
        r, c = self.ramp, self.cruise
        up = np.minimum(t, r)
        s = up * up / (2 * r)
        s = s + np.clip(t - r, 0.0, c)
        down = np.clip(t - r - c, 0.0, r)
        return s + down - down * down / (2 * r)

    def _scale(self, t):
        t = np.asarray(t, dtype=float)
        r, c = self.ramp, self.cruise
        return np.clip(np.minimum(t / r, (2 * r + c - t) / r), 0.0, 1.0) * (t >= 0)

    def pose_array(self, t) -> np.ndarray:
        s = self._s(t)
        vx, vy, wz = self.dir
        th = wz * s
        if abs(wz) < 1e-12:
            dx, dy = vx * s, vy * s
        else:
            dx = (vx * np.sin(th) - vy * (1 - np.cos(th))) / wz
            dy = (vx * (1 - np.cos(th)) + vy * np.sin(th)) / wz
        c0, s0 = math.cos(self.start.yaw), math.sin(self.start.yaw)
        return np.stack([self.start.x + c0 * dx - s0 * dy, self.start.y + s0 * dx + c0 * dy,
                         wrap_angle(self.start.yaw + th)], axis=-1)

    def twist_array(self, t) -> np.ndarray:
        return self._scale(t)[..., None] * self.dir


def _twist_by_difference(pose_fn: Callable, t, h: float = 1e-5) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    a, b = pose_fn(t - h), pose_fn(t + h)
    mid = pose_fn(t)
    dxw = (b[..., 0] - a[..., 0]) / (2 * h)
    dyw = (b[..., 1] - a[..., 1]) / (2 * h)
    wz = wrap_angle(b[..., 2] - a[..., 2]) / (2 * h)
    c, s = np.cos(mid[..., 2]), np.sin(mid[..., 2])
    return np.stack([c * dxw + s * dyw, -s * dxw + c * dyw, wz], axis=-1)


# sensors ---------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class SensorSpec:
    counts_per_rev: int = 1320
    odom_rate_hz: float = 50.0
    imu_rate_hz: float = 100.0
    scan_rate_hz: float = 10.0
    beams: int = 720
    range_max_m: float = 12.0
    range_min_m: float = 0.15
    slip_std: float = 0.02             # per-wheel relative slip (std), correlated over slip_corr_s
    slip_corr_s: float = 0.3
    gyro_std_radps: float = 0.005
    gyro_bias_radps: float = 0.01
    range_rel_std: float = 0.01
    dropout: float = 0.02
    mount: Pose2D = Pose2D(0.08, 0.0, 0.0)
    odom_latency_s: float = 0.004
    imu_latency_s: float = 0.002
    scan_latency_s: float = 0.015      # after the revolution ends
    mag_field_T: tuple[float, float, float] | None = None  # world field (x, y, z) to simulate
    mag_hard_iron_T: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mag_soft_iron: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    mag_std_T: float = 0.5e-6

    def noiseless(self) -> SensorSpec:
        return dataclasses.replace(self, slip_std=0.0, gyro_std_radps=0.0, gyro_bias_radps=0.0,
                                   range_rel_std=0.0, dropout=0.0, mag_std_T=0.0)


@dataclasses.dataclass(frozen=True)
class Person:
    """A moving circle: back and forth between ``a`` and ``b`` at ``speed_mps``."""

    a: tuple[float, float]
    b: tuple[float, float]
    speed_mps: float = 0.5
    radius_m: float = 0.2

    def at(self, t: float) -> tuple[float, float]:
        ax, ay = self.a
        bx, by = self.b
        length = math.hypot(bx - ax, by - ay)
        if length == 0 or self.speed_mps == 0:
            return ax, ay
        u = (t * self.speed_mps / length) % 2.0
        u = u if u <= 1.0 else 2.0 - u
        return ax + u * (bx - ax), ay + u * (by - ay)


def lab_grid(resolution: float = 0.05) -> OccupancyGrid:
    """An 8 m x 10 m room with three 0.3 m x 1 m blocks and a partition (like config/maps/lab)."""
    nx, ny = int(round(8.0 / resolution)), int(round(10.0 / resolution))
    occ = np.zeros((ny, nx), dtype=bool)
    w = max(1, int(round(0.05 / resolution)))
    occ[:w, :] = occ[-w:, :] = occ[:, :w] = occ[:, -w:] = True

    def box(x0, x1, y0, y1):
        occ[int(round(y0 / resolution)):int(round(y1 / resolution)),
            int(round(x0 / resolution)):int(round(x1 / resolution))] = True

    box(4.85, 5.15, 2.5, 3.5)
    box(1.1, 2.1, 3.25, 3.55)
    box(4.05, 4.35, 7.4, 8.4)
    box(2.6, 8.0, 6.0, 6.1)
    return OccupancyGrid(occ, resolution, Pose2D(0.0, 0.0, 0.0), name="lab_synthetic")


def add_boxes(grid: OccupancyGrid, boxes: Sequence[tuple[float, float, float, float]]) -> OccupancyGrid:
    """The grid with extra occupied axis-aligned boxes (x0, x1, y0, y1) in the map frame."""
    occ = np.array(grid.occupied)
    xy = grid.cell_to_world(*np.meshgrid(np.arange(grid.shape[1]), np.arange(grid.shape[0])))
    for x0, x1, y0, y1 in boxes:
        occ |= (xy[..., 0] >= x0) & (xy[..., 0] <= x1) & (xy[..., 1] >= y0) & (xy[..., 1] <= y1)
    return grid.with_occupied(occ)


class SyntheticRun:
    """All sensor messages of a run over ``[0, duration_s]``, in arrival order (see module doc)."""

    def __init__(self, world: OccupancyGrid, trajectory, kinematics, spec: SensorSpec = SensorSpec(),
                 duration_s: float = 30.0, seed: int = 0, people: Sequence[Person] = ()) -> None:
        self.world, self.traj, self.kin, self.spec = world, trajectory, kinematics, spec
        self.duration = float(duration_s)
        self.people = tuple(people)
        self.rng = np.random.default_rng(seed)
        self._caster = _RayCaster.from_grid(world) if _RayCaster is not None else None
        self._make_wheels()

    def truth(self, t: float) -> Pose2D:
        return Pose2D(*self.traj.pose_array(float(t)))

    # wheels: fine-grid integration of slipping wheel speeds, quantised at each odometry stamp
    def _make_wheels(self) -> None:
        sp = self.spec
        dt = 1e-3
        tg = np.arange(0.0, self.duration + 2 * dt, dt)
        w = self.kin.inverse_array(self.traj.twist_array(tg))           # (T, 4) true wheel speeds
        if sp.slip_std > 0:
            a = math.exp(-dt / sp.slip_corr_s)
            e = self.rng.standard_normal((len(tg), 4)) * (sp.slip_std * math.sqrt(1 - a * a))
            slip = lfilter([1.0], [1.0, -a], e, axis=0)
            w = w * (1.0 + slip)
        ang = np.concatenate([np.zeros((1, 4)), np.cumsum(0.5 * (w[1:] + w[:-1]) * dt, axis=0)])
        self._tg, self._ang, self._w = tg, ang, w

    def wheel_state(self, t: float) -> WheelState:
        i = min(int(round(t / 1e-3)), len(self._tg) - 1)
        counts = np.floor(self._ang[i] * (self.spec.counts_per_rev / (2 * math.pi))).astype(np.int64)
        return WheelState(stamp=t, encoder_counts=counts, wheel_speeds_radps=self._w[i])

    def imu_sample(self, t: float) -> ImuSample:
        sp = self.spec
        wz = float(self.traj.twist_array(t)[2])
        g = wz + sp.gyro_bias_radps + sp.gyro_std_radps * self.rng.standard_normal()
        mag = None
        if sp.mag_field_T is not None:
            yaw = float(self.traj.pose_array(t)[2])
            c, s = math.cos(yaw), math.sin(yaw)
            fx, fy, fz = sp.mag_field_T
            body = np.array([c * fx + s * fy, -s * fx + c * fy, fz])
            S = np.asarray(sp.mag_soft_iron, dtype=float).reshape(3, 3)
            mag = np.linalg.solve(S, body) + np.asarray(sp.mag_hard_iron_T) \
                + sp.mag_std_T * self.rng.standard_normal(3)
        return ImuSample(stamp=t, accel=np.array([0.0, 0.0, 9.81]), gyro=np.array([0.0, 0.0, g]), mag=mag)

    def scan(self, t0: float) -> LaserScan:
        sp = self.spec
        n = sp.beams
        period = 1.0 / sp.scan_rate_hz
        angles = -math.pi + (np.arange(n) + 1.0) * (2 * math.pi / n)
        offs = np.arange(n) * (period / n)
        poses = self.traj.pose_array(t0 + offs)                          # (n, 3)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        m = sp.mount
        ox = poses[:, 0] + c * m.x - s * m.y
        oy = poses[:, 1] + s * m.x + c * m.y
        world_ang = poses[:, 2] + m.yaw + angles
        org = np.stack([ox, oy], axis=-1)
        if self._caster is not None:
            r = self._caster.cast(org, world_ang, sp.range_max_m)
        else:
            r = raycast(self.world.distance, org, world_ang, sp.range_max_m)
        if self.people:
            dx, dy = np.cos(world_ang), np.sin(world_ang)
            tm = t0 + 0.5 * period
            for person in self.people:
                px, py = person.at(tm)
                bx, by = ox - px, oy - py
                b = bx * dx + by * dy
                cc = bx * bx + by * by - person.radius_m ** 2
                disc = b * b - cc
                with np.errstate(invalid="ignore"):
                    hit = np.where((disc >= 0) & (-b - np.sqrt(np.maximum(disc, 0)) > 0),
                                   -b - np.sqrt(np.maximum(disc, 0)), np.inf)
                r = np.minimum(r, hit)
        finite = np.isfinite(r)
        meas = np.where(finite, r * (1.0 + sp.range_rel_std * self.rng.standard_normal(n)), np.inf)
        meas[finite & (meas > sp.range_max_m)] = np.inf
        meas[self.rng.random(n) < sp.dropout] = np.nan
        return LaserScan(stamp=t0, angles=angles, ranges=meas, time_offsets=offs,
                         range_min=sp.range_min_m, range_max=sp.range_max_m, mount=m)

    def events(self) -> Iterator[tuple[float, str, object]]:
        """(arrival time, kind, message) in arrival order; scans are cast lazily."""
        sp = self.spec
        streams = []
        for kind, rate, lat in (("wheel", sp.odom_rate_hz, sp.odom_latency_s),
                                ("imu", sp.imu_rate_hz, sp.imu_latency_s),
                                ("scan", sp.scan_rate_hz, 1.0 / sp.scan_rate_hz + sp.scan_latency_s)):
            k = np.arange(int(self.duration * rate) + 1)
            stamps = k / rate
            if kind == "scan":
                stamps = stamps[stamps + 1.0 / rate <= self.duration]
            streams.append([(float(s) + lat, kind, float(s)) for s in stamps])
        for arrival, kind, stamp in heapq.merge(*streams):
            if kind == "wheel":
                yield arrival, kind, self.wheel_state(stamp)
            elif kind == "imu":
                yield arrival, kind, self.imu_sample(stamp)
            else:
                yield arrival, kind, self.scan(stamp)


def run_localizer(run: SyntheticRun, localizer, cycle_hz: float = 20.0,
                  on_cycle: Callable | None = None) -> dict:
    """Feed ``run``'s messages to ``localizer`` and compare its estimate with the truth at each
    control cycle. Returns the figures, the per-cycle errors and the localiser's stats."""
    handlers = {"wheel": localizer.on_wheel_state, "imu": localizer.on_imu, "scan": localizer.on_scan}
    period = 1.0 / cycle_hz
    next_cycle = period
    ests, truths, unhealthy = [], [], 0
    for arrival, kind, msg in run.events():
        while arrival > next_cycle:
            e = localizer.estimate(next_cycle)
            ests.append(e)
            truths.append(run.truth(next_cycle))
            unhealthy += not e.healthy
            if on_cycle is not None:
                on_cycle(next_cycle, e, truths[-1])
            next_cycle += period
        handlers[kind](msg)
    figures = localization_metrics(ests, truths)
    st = localizer.stats()
    figures.update(scan_match_rejected=st["scan_match_rejected"],
                   gated_measurements=st["gated_measurements"], unhealthy_cycles=unhealthy,
                   cycles=len(ests))
    return {"figures": figures, "estimates": ests, "truths": truths, "stats": st}
