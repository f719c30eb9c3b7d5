"""Taps: what the stack was handed and decided in one cycle, captured on the control thread.

The drivers, the stack and the DWA controller are wrapped in thin proxies that keep a reference
to what passes through (scans, IMU samples and wheel states are immutable, so a reference is a
snapshot) and delegate everything else. Nothing is encoded here: the telemetry writer process
does that (:mod:`robotnav.telemetry.recorder`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from robotnav.core.types import DeviceHealth, ImuSample, LaserScan, Pose2D, WheelState


@dataclasses.dataclass
class RawInputs:
    """What the stack read from its drivers in one cycle (and the events before it)."""

    scan: LaserScan | None = None
    wheels: WheelState | None = None
    imu: list[ImuSample] = dataclasses.field(default_factory=list)
    health: dict[str, DeviceHealth] = dataclasses.field(default_factory=dict)
    wheel_cmd: tuple[float, ...] | None = None
    events: list[dict] = dataclasses.field(default_factory=list)


class CycleTap:
    """Collects :class:`RawInputs` for the current cycle; :meth:`take` hands them over."""

    def __init__(self) -> None:
        self._cur = RawInputs()
        self._last_scan_stamp: float | None = None
        self._last_ws_stamp: float | None = None

    def scan(self, s: LaserScan | None) -> None:
        if s is not None and s.stamp != self._last_scan_stamp:
            self._cur.scan, self._last_scan_stamp = s, s.stamp

    def wheels(self, w: WheelState | None) -> None:
        if w is not None and w.stamp != self._last_ws_stamp:
            self._cur.wheels, self._last_ws_stamp = w, w.stamp

    def imu(self, samples: list[ImuSample]) -> None:
        self._cur.imu.extend(samples)

    def health(self, name: str, h: DeviceHealth) -> None:
        self._cur.health.setdefault(name, h)

    def wheel_cmd(self, speeds) -> None:
        self._cur.wheel_cmd = tuple(float(v) for v in speeds)

    def event(self, ev: dict) -> None:
        self._cur.events.append(ev)

    def take(self) -> RawInputs:
        out, self._cur = self._cur, RawInputs()
        return out


class _Proxy:
    def __init__(self, inner: Any, tap: CycleTap) -> None:
        object.__setattr__(self, "_inner", inner)
        object.__setattr__(self, "_tap", tap)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class LidarTap(_Proxy):
    def latest_scan(self) -> LaserScan | None:
        s = self._inner.latest_scan()
        self._tap.scan(s)
        return s

    def health(self) -> DeviceHealth:
        h = self._inner.health()
        self._tap.health("lidar", h)
        return h


class ImuTap(_Proxy):
    def read_samples(self) -> list[ImuSample]:
        out = self._inner.read_samples()
        self._tap.imu(out)
        return out

    def health(self) -> DeviceHealth:
        h = self._inner.health()
        self._tap.health("imu", h)
        return h


class MotorsTap(_Proxy):
    def latest_state(self) -> WheelState | None:
        w = self._inner.latest_state()
        self._tap.wheels(w)
        return w

    def link_health(self) -> DeviceHealth:
        h = self._inner.link_health()
        self._tap.health("motors", h)
        return h

    def command(self, wheel_speeds_radps) -> None:
        self._inner.command(wheel_speeds_radps)
        self._tap.wheel_cmd(wheel_speeds_radps)


def tap_drivers(drivers: Any, tap: CycleTap) -> Any:
    """The same Drivers (a dataclass with lidar, imu, motors) with each wrapped in its tap."""
    return dataclasses.replace(drivers, lidar=LidarTap(drivers.lidar, tap), imu=ImuTap(drivers.imu, tap),
                               motors=MotorsTap(drivers.motors, tap))


@dataclasses.dataclass(frozen=True)
class DwaSnapshot:
    """The DWA's candidates and totals, copied (the controller reuses its scratch arrays)."""

    start: Pose2D
    candidates: np.ndarray   # (K, 3)
    total: np.ndarray        # (K,)
    admissible: np.ndarray   # (K,) bool
    best_index: int
    times: np.ndarray


class DwaTap:
    """Wraps the navigation mode's controller: keeps a copy of its last result's candidates."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner
        self.last: DwaSnapshot | None = None

    def compute(self, *args: Any, **kwargs: Any) -> Any:
        res = self._inner.compute(*args, **kwargs)
        try:
            self.last = DwaSnapshot(res.start, np.array(res.candidates, dtype=float),
                                    np.array(res.scores.total, dtype=float), np.array(res.admissible, bool),
                                    int(res.best_index), np.array(res.times, dtype=float))
        except AttributeError:  # a controller without candidates: nothing to show
            self.last = None
        return res

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


class LocalizerTap(_Proxy):
    """Keeps the last estimate handed out (the stack's own call: no second EKF prediction for the
    recorder) and records a pose reset (``robotnav pose``) as an event replay applies before its
    cycle."""

    def __init__(self, inner: Any, tap: CycleTap) -> None:
        super().__init__(inner, tap)
        object.__setattr__(self, "last_estimate", None)

    def estimate(self, t: float | None = None) -> Any:
        est = self._inner.estimate(t)
        object.__setattr__(self, "last_estimate", est)
        return est

    def reset(self, pose: Pose2D, t: float) -> None:
        self._tap.event({"kind": "pose", "pose": [pose.x, pose.y, pose.yaw], "t": float(t)})
        self._inner.reset(pose, t)
