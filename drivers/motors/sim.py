"""The simulated motor controller: the MCU's contract over the simulated wheels.

Commands go to the world's wheels (which have the motor lag, saturation and slip). The simulated
firmware runs after every physics step (a world step hook): a command-timeout watchdog stops the
wheels when no command came for ``watchdog_s``, and a report with the encoder counts and the
measured wheel speeds (from count differences over the report period, as the MCU measures them)
is published at ``report_rate_hz``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from drivers.base import DriverDeps, MotorController
from robotnav.core.configschema import param
from robotnav.core.types import DeviceInfo


class SimMotors(MotorController):
    @dataclasses.dataclass(frozen=True)
    class Params:
        report_rate_hz: float = param(50.0, ge=10.0, le=1000.0)
        watchdog_s: float = param(0.2, ge=0.01, le=5.0)
        stale_after_s: float = param(0.2, ge=0.005, le=10.0, doc="when DriverDeps gives none (wiring gives safety.wheel_timeout_s)")

    def __init__(self, params: Params, deps: DriverDeps) -> None:
        world = deps.need_world("the simulated motor controller")
        wmax = world.robot.max_wheel_speed_radps if deps.max_wheel_speed_radps is None else deps.max_wheel_speed_radps
        super().__init__(deps.clock, wmax, deps.stale_or(params.stale_after_s))
        self.params = params
        self.world = world
        self.rng = deps.rng if deps.rng is not None else np.random.default_rng(0)
        self._period = 1.0 / params.report_rate_hz
        self._last_cmd_t = -math.inf
        self._next_report = math.inf
        self._prev_counts: list[int] | None = None
        self._prev_t = 0.0
        self._tripped = True  # nothing commanded yet: the wheels are stopped

    def _open(self) -> None:
        self.world.add_step_hook(self._firmware)
        self._next_report = self.clock.now()
        self._firmware(self.clock.now())

    def _close(self) -> None:
        self.world.set_wheel_command([0.0] * 4)
        self.world.remove_step_hook(self._firmware)

    def _send_command(self, wheel_speeds_radps: np.ndarray) -> None:
        self.world.set_wheel_command(wheel_speeds_radps.tolist())
        self._last_cmd_t = self.clock.now()
        self._tripped = False

    def _send_stop(self) -> None:
        self.world.set_wheel_command([0.0] * 4)
        self._last_cmd_t = self.clock.now()

    def _firmware(self, t: float) -> None:
        """The MCU's loop, run after every physics step."""
        if not self._tripped and t - self._last_cmd_t > self.params.watchdog_s:
            self.world.set_wheel_command([0.0] * 4)
            self._tripped = True
            self.count("watchdog_trips")
        if t + 1e-9 >= self._next_report:
            counts = self.world.encoder_counts()
            if self._prev_counts is None or t <= self._prev_t:
                speeds = [0.0] * 4
            else:
                k = 2.0 * math.pi / self.world.robot.encoder_counts_per_rev / (t - self._prev_t)
                speeds = [(c - p) * k for c, p in zip(counts, self._prev_counts, strict=True)]
            self._prev_counts, self._prev_t = counts, t
            self._next_report += self._period * max(1, math.floor((t - self._next_report) / self._period) + 1)
            self._publish_wheels(t, counts, speeds)

    @property
    def watchdog_tripped(self) -> bool:
        return self._tripped

    def _info(self) -> DeviceInfo:
        return DeviceInfo(model="simulated motor controller", firmware="sim")
