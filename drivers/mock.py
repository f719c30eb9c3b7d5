"""Test doubles that behave like the real devices (gpiozero's MockPin idea).

``MockLidar`` sees a circular room around the robot, ``MockImu`` a robot at rest, ``MockMotors`` an
ideal MCU whose wheels follow the command at once and whose encoders integrate it, with the
firmware's watchdog. They produce data from the injected clock, so tests need no threads or sleeps.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from drivers.base import DriverDeps, Imu, Lidar, MotorController
from robotnav.core.configschema import param
from robotnav.core.types import DeviceInfo, ImuSample, LaserScan

GRAVITY_MPS2 = 9.80665


class MockLidar(Lidar):
    @dataclasses.dataclass(frozen=True)
    class Params:
        beams: int = param(360, ge=8, le=8192)
        rate_hz: float = param(10.0, ge=1.0, le=50.0)
        room_radius_m: float = param(3.0, gt=0, le=100.0)

    def __init__(self, params: Params, deps: DriverDeps) -> None:
        super().__init__(deps.clock, deps.stale_or(0.5))
        self.params = params
        self._next_t: float | None = None
        self._queued: list[LaserScan] = []

    def feed(self, scan: LaserScan) -> None:
        """Hand the driver a scan, as a reader thread would."""
        self._queued.append(scan)

    def _poll(self) -> None:
        if self._queued:
            while self._queued:
                self._publish_scan(self._queued.pop(0))
            return
        now = self.clock.now()
        if not self._opened or (self._next_t is not None and now < self._next_t):
            return
        p = self.params
        period = 1.0 / p.rate_hz
        n = p.beams
        self._publish_scan(LaserScan(
            stamp=now - period, angles=np.linspace(-math.pi, math.pi, n, endpoint=False) + math.pi / n,
            ranges=np.full(n, p.room_radius_m), time_offsets=np.arange(n) * (period / n)))
        self._next_t = now + period

    def _info(self) -> DeviceInfo:
        return DeviceInfo(model="mock lidar", firmware="0", hardware="0", serial="MOCK")


class MockImu(Imu):
    @dataclasses.dataclass(frozen=True)
    class Params:
        rate_hz: float = param(100.0, ge=1.0, le=1000.0)
        gyro_z_radps: float = param(0.0, ge=-50.0, le=50.0)

    def __init__(self, params: Params, deps: DriverDeps) -> None:
        super().__init__(deps.clock, deps.stale_or(0.1))
        self.params = params
        self._last_t: float | None = None

    def _poll(self) -> None:
        if not self._opened:
            return
        now = self.clock.now()
        dt = 1.0 / self.params.rate_hz
        t = now if self._last_t is None else self._last_t + dt
        while t <= now + 1e-12:
            self._publish_sample(ImuSample(stamp=t, accel=np.array([0.0, 0.0, GRAVITY_MPS2]),
                                           gyro=np.array([0.0, 0.0, self.params.gyro_z_radps]),
                                           mag=np.array([2e-5, 0.0, -4e-5])))
            self._last_t = t
            t += dt

    def _identity(self) -> DeviceInfo:
        return DeviceInfo(model="mock imu")


class MockMotors(MotorController):
    """An ideal MCU: speeds follow commands at once; encoders integrate them; watchdog stops."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        counts_per_rev: int = param(2048, ge=1, le=1 << 20)
        watchdog_s: float = param(0.2, ge=0.01, le=5.0)

    def __init__(self, params: Params, deps: DriverDeps) -> None:
        wmax = 30.0 if deps.max_wheel_speed_radps is None else deps.max_wheel_speed_radps
        super().__init__(deps.clock, wmax, deps.stale_or(0.2))
        self.params = params
        # the robot's encoders when the application says (wiring does), else the mock's own
        self.counts_per_rev = params.counts_per_rev if deps.counts_per_rev is None else int(deps.counts_per_rev)
        self.sent: list[tuple[float, np.ndarray]] = []  # (time, command) as the MCU received it
        self._speed = np.zeros(4)
        self._angle = np.zeros(4)  # wheel angle, rad
        self._t = deps.clock.now()
        self._last_cmd_t = -math.inf

    def _advance(self) -> None:
        now = self.clock.now()
        if now - self._last_cmd_t > self.params.watchdog_s:
            # the wheels ran until the watchdog tripped, then stopped
            run_until = max(self._t, min(now, self._last_cmd_t + self.params.watchdog_s))
            self._angle += self._speed * (run_until - self._t)
            self._speed[:] = 0.0
        else:
            self._angle += self._speed * (now - self._t)
        self._t = now

    def _send_command(self, wheel_speeds_radps: np.ndarray) -> None:
        self._advance()
        self._speed = wheel_speeds_radps.copy()
        self._last_cmd_t = self.clock.now()
        self.sent.append((self._last_cmd_t, self._speed.copy()))

    def _send_stop(self) -> None:
        self._advance()
        self._speed[:] = 0.0
        self._last_cmd_t = self.clock.now()
        self.sent.append((self._last_cmd_t, self._speed.copy()))

    def _poll(self) -> None:
        if not self._opened:
            return
        self._advance()
        counts = np.floor(self._angle / (2 * math.pi) * self.counts_per_rev)
        self._publish_wheels(self._t, counts.tolist(), self._speed.tolist())
