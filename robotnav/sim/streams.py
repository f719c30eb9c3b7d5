"""Sensor streams from a prescribed trajectory, for testing and benchmarking the localiser.

A trajectory (:mod:`robotnav.sim.trajectories`) gives the true pose and body twist at any times.
From it :class:`SyntheticRun` makes what the drivers would deliver, each stamped and delivered
late by its own latency so the streams interleave out of order as on the robot:

- ``WheelState`` at ``odom_rate_hz``: the true wheel speeds (inverse kinematics) times a
  per-wheel slip factor (slowly varying noise), integrated on a 1 ms grid and quantised to whole
  encoder counts (cumulative, signed);
- ``ImuSample`` at ``imu_rate_hz``: gyro z = true yaw rate + a constant bias + white noise
  (optionally a magnetometer with hard/soft iron);
- ``LaserScan`` at ``scan_rate_hz``: a scan of the *scene* (the map plus unmapped clutter and
  moving people, :class:`robotnav.sim.scene.Scene`) from the trajectory
  (:func:`robotnav.sim.synthetic_scans.scan_along`: each beam at its own time, range noise
  proportional to range, random dropouts).

``run_localizer`` feeds a stream to a localiser and samples (estimate, truth) at a control rate.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
from typing import Callable, Iterator

import numpy as np

from robotnav.core.types import ImuSample, LaserScan, Pose2D, WheelState
from robotnav.localization.metrics import localization_metrics
from robotnav.sim.scene import Scene
from robotnav.sim.synthetic_scans import LidarModel, scan_along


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

    def lidar(self) -> LidarModel:
        return LidarModel(beams=self.beams, period_s=1.0 / self.scan_rate_hz,
                          range_min_m=self.range_min_m, range_max_m=self.range_max_m,
                          range_noise_frac=self.range_rel_std, dropout_prob=self.dropout,
                          mount=self.mount)


class SyntheticRun:
    """All sensor messages of a run over ``[0, duration_s]``, in arrival order (see module doc)."""

    def __init__(self, scene: Scene, trajectory, kinematics, spec: SensorSpec = SensorSpec(),
                 duration_s: float = 30.0, seed: int = 0) -> None:
        self.scene, self.traj, self.kin, self.spec = scene, trajectory, kinematics, spec
        self.lidar = spec.lidar()
        self.duration = float(duration_s)
        self.rng = np.random.default_rng(seed)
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
            from scipy.signal import lfilter  # here: scipy.signal is slow to import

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
        return scan_along(self.scene, t0, self.traj, self.lidar, self.rng)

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
