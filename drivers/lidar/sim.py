"""The simulated lidar: ray-casts the simulated world, as the RPLidar would see it.

A revolution takes ``1 / rate_hz``; beam ``i`` of ``beams`` is measured ``i / beams`` of the way
round (counter-clockwise in the laser frame), cast from the robot's true pose *at that moment*,
so motion skews a scan exactly as on the real sensor. Ranges get Gaussian noise of
``range_noise_frac`` of the range (plus ``range_noise_floor_m``); a beam drops out (NaN) with
probability ``dropout_prob``; nothing within ``range_max_m`` reads ``inf``, closer than
``range_min_m`` reads 0 (the sensor reports no distance). A scan is produced from the clock in
``_poll()`` once its revolution is complete; if several revolutions completed since the last
poll, only the newest is produced (the older ones count as ``missed_scans``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from drivers.base import Lidar
from robotnav.configschema import Invalid, param
from robotnav.types import DeviceInfo, LaserScan, Pose2D


class SimLidar(Lidar):
    @dataclasses.dataclass(frozen=True)
    class Params:
        beams: int = param(720, ge=8, le=8192)
        rate_hz: float = param(10.0, ge=1.0, le=50.0)
        range_min_m: float = param(0.15, ge=0.0)
        range_max_m: float = param(12.0, gt=0.0)
        range_noise_frac: float = param(0.01, ge=0.0, lt=0.5)
        range_noise_floor_m: float = param(0.0, ge=0.0)
        dropout_prob: float = param(0.01, ge=0.0, lt=1.0)
        mount_x_m: float = 0.0
        mount_y_m: float = 0.0
        mount_yaw_rad: float = param(0.0, ge=-math.pi, le=math.pi)
        stale_after_s: float = param(0.5, gt=0.0)

        def check(self) -> None:
            if self.range_max_m <= self.range_min_m:
                raise Invalid("range_max_m", f"a number > range_min_m ({self.range_min_m:g})",
                              self.range_max_m)

    def __init__(self, params: Params, *, clock, world, rng: np.random.Generator | None = None,
                 **_) -> None:
        super().__init__(clock, params.stale_after_s)
        self.params = params
        self.world = world
        self.rng = rng if rng is not None else np.random.default_rng(0)
        n = params.beams
        self.period_s = 1.0 / params.rate_hz
        self._angles = -math.pi + (np.arange(n) + 1.0) * (2.0 * math.pi / n)  # in (-pi, pi]
        self._offsets = np.arange(n) * (self.period_s / n)
        self.mount = Pose2D(params.mount_x_m, params.mount_y_m, params.mount_yaw_rad)
        self._start: float | None = None  # start time of the revolution in progress

    def _open(self) -> None:
        self._start = self.clock.now()

    def _poll(self) -> None:
        if not self._opened or self._start is None:
            return
        now = self.clock.now()
        done = math.floor((now - self._start) / self.period_s + 1e-9)
        if done < 1:
            return
        if done > 1:
            self.count("missed_scans", done - 1)
        t0 = self._start + (done - 1) * self.period_s
        self._start += done * self.period_s
        self._publish_scan(self._measure(t0))

    def _measure(self, t0: float) -> LaserScan:
        p = self.params
        times = t0 + self._offsets
        r = self.world.scan(times, self._angles, self.mount, p.range_max_m)
        n = r.size
        hit = np.isfinite(r)
        noise = self.rng.standard_normal(n)
        drop = self.rng.random(n) < p.dropout_prob
        sigma = p.range_noise_frac * np.where(hit, r, 0.0) + p.range_noise_floor_m
        meas = np.where(hit, r + sigma * noise, np.inf)
        meas = np.where(hit & (meas > p.range_max_m), np.inf, meas)
        meas = np.where(hit & (meas < p.range_min_m), 0.0, meas)
        meas[drop] = np.nan
        return LaserScan(stamp=t0, angles=self._angles, ranges=meas, time_offsets=self._offsets,
                         range_min=p.range_min_m, range_max=p.range_max_m, mount=self.mount)

    def _info(self) -> DeviceInfo:
        return DeviceInfo(model="simulated lidar", firmware="sim", hardware="sim", serial="SIM")
