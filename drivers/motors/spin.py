"""The wheel test (``robotnav probe motors --spin``): spin each wheel in turn, slowly, and see
which encoder moves, which way and how fast, so a swapped or reversed motor is found before the
robot's first drive (wheels off the ground).

A motor plugged into another wheel's port turns that wheel while the commanded wheel's encoder
stays still; a reversed motor (or encoder) counts backwards. Behind the MCU's speed loop either
fault runs away (the loop pushes harder and harder): a spin stops as soon as any wheel turns
faster than ``runaway_factor`` times the test speed.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from drivers.base import MotorController
from robotnav.core.clock import Clock
from robotnav.core.errors import DeviceError
from robotnav.core.types import WHEEL_ORDER, WheelState

MOVED_FRACTION = 0.25  # an encoder turning at least this fraction of the test speed moved
SLOW_FRACTION = 0.5    # the commanded wheel at less than this fraction of the test speed is slow


@dataclasses.dataclass(frozen=True)
class SpinResult:
    """One wheel's spin: the rate each encoder measured meanwhile (rad/s, WHEEL_ORDER)."""

    commanded: int
    speed_radps: float
    rates_radps: tuple[float, float, float, float]
    duration_s: float
    runaway: bool

    @property
    def moved(self) -> list[int]:
        return [i for i, r in enumerate(self.rates_radps) if abs(r) >= MOVED_FRACTION * self.speed_radps]

    @property
    def fastest(self) -> int | None:
        moved = self.moved
        return max(moved, key=lambda i: abs(self.rates_radps[i])) if moved else None

    @property
    def verdict(self) -> str:
        """ok, slow, reversed, swapped, not moving (and 'runs away' where the loop ran away)."""
        j = self.fastest
        if j is None:
            return "not moving"
        if j != self.commanded:
            return "swapped"
        rate = self.rates_radps[j]
        if rate < 0:
            return "reversed"
        if len(self.moved) > 1:
            return "others moved too"
        if self.runaway:
            return "runs away"
        return "slow" if rate < SLOW_FRACTION * self.speed_radps else "ok"

    def line(self) -> str:
        name = WHEEL_ORDER[self.commanded]
        j = self.fastest
        if j is None:
            what = "no encoder moved"
        else:
            r = self.rates_radps[j]
            what = f"{WHEEL_ORDER[j]} moved {r:+.2f} rad/s ({r / (2 * math.pi):+.2f} rev/s)"
            others = [i for i in self.moved if i != j]
            if others:
                what += ", also " + ", ".join(f"{WHEEL_ORDER[i]} {self.rates_radps[i]:+.2f}" for i in others)
        flag = self.verdict.upper() if self.verdict != "ok" else "ok"
        extra = " (stopped early: running away)" if self.runaway else ""
        return f"{name:<11} commanded {self.speed_radps:+.2f} rad/s -> {what}  {flag}{extra}"

    def as_dict(self) -> dict:
        j = self.fastest
        return {"wheel": WHEEL_ORDER[self.commanded], "commanded_radps": self.speed_radps,
                "moved": None if j is None else WHEEL_ORDER[j],
                "rate_radps": None if j is None else self.rates_radps[j],
                "rates_radps": dict(zip(WHEEL_ORDER, self.rates_radps, strict=True)),
                "verdict": self.verdict, "runaway": self.runaway, "duration_s": self.duration_s}


def summary(results: Sequence[SpinResult]) -> list[str]:
    """The faults, one line each (swapped pairs named once); empty when every wheel is right."""
    out: list[str] = []
    by = {r.commanded: r for r in results}
    done: set[int] = set()
    for r in results:
        v, i = r.verdict, r.commanded
        if v == "ok" or i in done:
            continue
        j = r.fastest
        if v == "swapped" and j is not None:
            back = by.get(j)
            if back is not None and back.fastest == i:
                out.append(f"{WHEEL_ORDER[i]} and {WHEEL_ORDER[j]} are swapped (motor ports)")
                done |= {i, j}
                continue
            out.append(f"{WHEEL_ORDER[i]}'s motor turns {WHEEL_ORDER[j]}")
        elif v == "reversed":
            out.append(f"{WHEEL_ORDER[i]} is reversed (motor leads or encoder channels)")
        else:
            out.append(f"{WHEEL_ORDER[i]}: {v}")
        done.add(i)
    return out


def _state(motors: MotorController) -> WheelState:
    s = motors.latest_state()
    if s is None:
        raise DeviceError("motors: no wheel state from the motor controller")
    return s


STILL_RADPS = 0.01  # every wheel slower than this: standing still (below one count per sample)


def _still(motors: MotorController, speed_radps: float) -> bool:
    """Every wheel at a standstill (a miswired wheel's speed loop runs away from any motion left)."""
    s = motors.latest_state()
    return s is not None and float(np.max(np.abs(s.wheel_speeds_radps))) < STILL_RADPS


def _halt(motors: MotorController, clock: Clock, speed_radps: float, timeout_s: float = 3.0) -> None:
    """E-stop (the MCU brakes with the drive off and resets its loops), wait for the wheels to
    stand still, clear the e-stop. A controller without an e-stop gets STOPs."""
    estop = getattr(motors, "estop", None)
    clear = getattr(motors, "clear_faults", None)
    if callable(estop):
        estop("safety")  # the MCU brakes with the drive off
    t_end = clock.now() + timeout_s
    while clock.now() < t_end and not _still(motors, speed_radps):
        motors.stop()
        clock.sleep_until(clock.now() + 0.05)
    if not _still(motors, speed_radps):
        raise DeviceError(f"motors: the wheels did not stop within {timeout_s:g} s of an e-stop: cut the power")
    clock.sleep_until(clock.now() + 0.2)  # at rest for a while before the drive comes back
    if callable(clear):
        clear(["estop"])
        t_end = clock.now() + 1.0  # the next status says the e-stop is cleared
        while clock.now() < t_end and not motors.health().ok:
            clock.sleep_until(clock.now() + 0.02)


def spin_wheels(motors: MotorController, clock: Clock, *, counts_per_rev: int, speed_radps: float = 3.0,
                spin_s: float = 1.0, settle_s: float = 0.5, period_s: float = 0.05,
                runaway_factor: float = 3.0, wheels: Sequence[int] = (0, 1, 2, 3)) -> list[SpinResult]:
    """Spin each of ``wheels`` at ``speed_radps`` for ``spin_s`` (commands every ``period_s``,
    the MCU's watchdog fed), stop and let the wheels settle between spins. The rates come from the
    encoder counts over each spin (stamps of the wheel states)."""
    k = 2.0 * math.pi / counts_per_rev
    results = []
    try:
        for i in wheels:
            cmd = np.zeros(4)
            cmd[i] = speed_radps
            a = _state(motors)
            t_end = clock.now() + spin_s
            runaway = False
            t_next = clock.now()
            while clock.now() < t_end:
                motors.command(cmd)
                t_next += period_s
                clock.sleep_until(t_next)
                h = motors.link_health()
                if not h.ok:  # commands or states lost: no verdict is better than a wrong one
                    raise DeviceError(f"motors: the link failed during the wheel test ({h.status}); "
                                      f"nothing concluded")
                s = motors.latest_state()
                if s is not None and np.max(np.abs(s.wheel_speeds_radps)) > runaway_factor * abs(speed_radps):
                    runaway = True
                    break
            b = _state(motors)
            motors.stop()
            if runaway:  # the speed loop cannot stop a miswired wheel: brake it with the e-stop
                _halt(motors, clock, speed_radps)
            dt = b.stamp - a.stamp
            if dt <= 0:
                raise DeviceError("motors: the wheel state did not advance during a spin")
            rates = (np.asarray(b.encoder_counts, dtype=float) - a.encoder_counts) * k / dt
            results.append(SpinResult(i, float(speed_radps), (float(rates[0]), float(rates[1]), float(rates[2]),
                                      float(rates[3])), float(dt), runaway))
            clock.sleep_until(clock.now() + settle_s)
            if not _still(motors, speed_radps):
                _halt(motors, clock, speed_radps)
    finally:
        motors.stop()
    return results
