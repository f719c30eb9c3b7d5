"""The simulated lidar: ray-casts the simulated world, as the RPLidar would see it.

A revolution takes ``1 / rate_hz``; beam ``i`` of ``beams`` is measured ``i / beams`` of the way
round (counter-clockwise in the laser frame), cast from the robot's true pose *at that moment*,
so motion skews a scan exactly as on the real sensor. The beams are cast from the true mount
(the world's ``sim.truth``, else ``mount_*``); the scan reports the believed mount (``mount_*``). Ranges get Gaussian noise of
``range_noise_frac`` of the range (plus ``range_noise_floor_m``); a beam drops out (NaN) with
probability ``dropout_prob``; nothing within ``range_max_m`` reads ``inf``, closer than
``range_min_m`` reads 0 (the sensor reports no distance).

Like the real driver's reader thread, the work happens beside the control loop, in a world step
hook: as the physics steps pass, the beams whose time has come are cast, ``cast_chunk`` of them
at a time (by default the whole revolution, once it is over: one compiled pass per revolution
rather than five, each pass costing ~30 µs of calling overhead here), each beam from the pose
history at its own time, so the batching changes nothing but the cost; when the revolution is
complete it is published. ``latest_scan()`` only picks up the newest revolution.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from drivers.base import DriverDeps, Lidar
from robotnav.core.configschema import Invalid, param
from robotnav.core.types import DeviceInfo, LaserScan, Pose2D


class SimLidar(Lidar):
    @dataclasses.dataclass(frozen=True)
    class Params:
        beams: int = param(720, ge=8, le=8192)
        rate_hz: float = param(10.0, ge=1.0, le=50.0)
        range_min_m: float = param(0.15, ge=0.0, le=10.0)
        range_max_m: float = param(12.0, gt=0.0, le=100.0)
        range_noise_frac: float = param(0.01, ge=0.0, lt=0.5)
        range_noise_floor_m: float = param(0.0, ge=0.0, le=1.0)
        dropout_prob: float = param(0.01, ge=0.0, lt=1.0)
        mount_x_m: float = param(0.0, ge=-5.0, le=5.0)
        mount_y_m: float = param(0.0, ge=-5.0, le=5.0)
        mount_yaw_rad: float = param(0.0, ge=-math.pi, le=math.pi)
        stale_after_s: float = param(0.5, ge=0.01, le=10.0, doc="when DriverDeps gives none (wiring gives safety.scan_timeout_s)")

        def check(self) -> None:
            if self.range_max_m <= self.range_min_m:
                raise Invalid("range_max_m", f"a number > range_min_m ({self.range_min_m:g})",
                              self.range_max_m)

    def __init__(self, params: Params, deps: DriverDeps, cast_chunk: int | None = None) -> None:
        """``cast_chunk``: beams cast together (default: a whole revolution)."""
        super().__init__(deps.clock, deps.stale_or(params.stale_after_s))
        self.params = params
        self.world = deps.need_world("the simulated lidar")
        self.rng = deps.rng if deps.rng is not None else np.random.default_rng(0)
        n = params.beams
        self.period_s = 1.0 / params.rate_hz
        self._angles = -math.pi + (np.arange(n) + 1.0) * (2.0 * math.pi / n)  # in (-pi, pi]
        self._offsets = np.arange(n) * (self.period_s / n)
        for fixed in (self._angles, self._offsets):  # read-only: every scan shares them, uncopied
            fixed.setflags(write=False)
        self.mount = Pose2D(params.mount_x_m, params.mount_y_m, params.mount_yaw_rad)  # as believed
        # the beams are cast from where the lidar really sits (the world's sim.truth, if it says)
        truth = getattr(self.world, "truth", None)
        self._cast_mount = self.mount if truth is None else Pose2D(
            truth.pick("lidar_mount_x_m", params.mount_x_m), truth.pick("lidar_mount_y_m", params.mount_y_m),
            truth.pick("lidar_mount_yaw_rad", params.mount_yaw_rad))
        self._start: float | None = None  # start time of the revolution in progress
        self._next = 0  # its next beam to cast
        self._true = np.empty(n)  # its true ranges so far
        self._chunk = n if cast_chunk is None else max(1, int(cast_chunk))  # beams cast together

    def _open(self) -> None:
        self._start = self.clock.now()
        self._next = 0
        self.world.add_step_hook(self._on_step)

    def _close(self) -> None:
        self.world.remove_step_hook(self._on_step)
        self._start = None

    def _on_step(self, t: float) -> None:
        """After a physics step at ``t``: cast the beams due; publish a completed revolution."""
        n = self.params.beams
        while self._start is not None:
            # beams measured before t (a beam at t itself is cast with the next step)
            due = min(n, math.ceil((t - self._start) / self.period_s * n - 1e-6))
            if due > self._next and due >= min(n, self._next + self._chunk):
                self._cast(self._next, due)
                self._next = due
            if self._next < n or t + 1e-9 < self._start + self.period_s:
                return
            t0 = self._start
            self._start += self.period_s
            self._next = 0
            self._publish_scan(self._finish(t0, self._true))

    def _cast(self, i0: int, i1: int) -> None:
        assert self._start is not None  # called only while a revolution is in progress
        times = self._start + self._offsets[i0:i1]
        self._true[i0:i1] = self.world.scan(times, self._angles[i0:i1], self._cast_mount,
                                            self.params.range_max_m)

    def _measure(self, t0: float) -> LaserScan:
        """A whole revolution starting at ``t0`` at once (within the world's pose history)."""
        times = t0 + self._offsets
        r = self.world.scan(times, self._angles, self._cast_mount, self.params.range_max_m)
        return self._finish(t0, r)

    def _finish(self, t0: float, r: np.ndarray) -> LaserScan:
        """The revolution as measured: true ranges ``r`` with noise, dropouts and range limits."""
        p = self.params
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
