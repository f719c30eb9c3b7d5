"""``--hil-faults FILE``: faults scheduled on the emulated devices, and what the robot did.

The file (YAML) lists faults by kind, each at a time from the start of the mission::

    faults:
      - {kind: lidar_silence, at_s: 4.0, duration_s: 2.0}     # the lidar stops talking
      - {kind: lidar_garbage, at_s: 7.0, bytes: 300}          # stray bytes between packets
      - {kind: lidar_desync, at_s: 8.0, drop_bytes: 3}        # bytes lost: packets out of step
      - {kind: mcu_unplug, at_s: 9.0, duration_s: 1.5}        # the MCU's USB cable pulled
      - {kind: mcu_corrupt, at_s: 12.0, duration_s: 3.0, fraction: 0.01}  # 1 % of bytes flipped
      - {kind: mcu_version_mismatch, at_s: 16.0, duration_s: 2.0, protocol_version: 99}
      - {kind: i2c_errors, at_s: 3.0, duration_s: 2.0}        # every I2C transfer fails (EIO)

It is validated like the config files: one line naming the file, the key (``faults[2].at_s``) and
what was expected. Faults on one device may not overlap in time.

:class:`FaultRunner` applies them from a thread on the mission's clock. :class:`FaultObserver`
watches the control loop's cycles and reports, for each fault: when it was applied and cleared,
when the stack noticed (its own staleness check names the device, or the device's health fails),
when the robot stopped (the command sent was zero), when it resumed moving, and the checks that
the stop came within one cycle of noticing and within the staleness timeout.
"""

from __future__ import annotations

import dataclasses
import errno
import itertools
import logging
import math
import pathlib
import threading
from typing import Any, Sequence

from robotnav.core.configschema import Context, Invalid, _show, load_section, param, read_yaml
from robotnav.core.errors import ConfigError

log = logging.getLogger(__name__)

MAX_FAULTS = 100
MAX_AT_S = 24 * 3600.0
MAX_DURATION_S = 3600.0


@dataclasses.dataclass(frozen=True)
class LidarSilence:
    """The lidar sends nothing and ignores commands for ``duration_s``."""

    at_s: float = param(ge=0.0, le=MAX_AT_S)
    duration_s: float = param(gt=0.0, le=MAX_DURATION_S)
    device = "lidar"


@dataclasses.dataclass(frozen=True)
class LidarGarbage:
    """``bytes`` random bytes on the line between two packets."""

    at_s: float = param(ge=0.0, le=MAX_AT_S)
    bytes: int = param(256, ge=1, le=100_000)
    device = "lidar"


@dataclasses.dataclass(frozen=True)
class LidarDesync:
    """``drop_bytes`` bytes lost on the wire (not a whole packet): the stream is out of step."""

    at_s: float = param(ge=0.0, le=MAX_AT_S)
    drop_bytes: int = param(3, ge=1, le=4, doc="1-4: less than a 5-byte packet")
    device = "lidar"


@dataclasses.dataclass(frozen=True)
class McuUnplug:
    """The MCU's link is unplugged for ``duration_s`` (its pty disappears, or it leaves the CAN bus)."""

    at_s: float = param(ge=0.0, le=MAX_AT_S)
    duration_s: float = param(gt=0.0, le=MAX_DURATION_S)
    device = "motors"


@dataclasses.dataclass(frozen=True)
class McuCorrupt:
    """A ``fraction`` of the bytes each way has one bit flipped, for ``duration_s`` (serial only)."""

    at_s: float = param(ge=0.0, le=MAX_AT_S)
    duration_s: float = param(gt=0.0, le=MAX_DURATION_S)
    fraction: float = param(0.01, gt=0.0, le=0.5)
    device = "motors"


@dataclasses.dataclass(frozen=True)
class McuVersionMismatch:
    """The MCU drops off the link and comes back rebooted claiming ``protocol_version``; after
    ``duration_s`` it reboots again with the right one."""

    at_s: float = param(ge=0.0, le=MAX_AT_S)
    duration_s: float = param(gt=0.0, le=MAX_DURATION_S)
    protocol_version: int = param(99, ge=0, le=255)
    device = "motors"

    def check(self) -> None:
        from firmware_proto.catalog import catalog

        if self.protocol_version == catalog().protocol_version:
            raise Invalid("protocol_version", f"a version other than the host's "
                          f"({catalog().protocol_version})", self.protocol_version)


@dataclasses.dataclass(frozen=True)
class I2cErrors:
    """Every I2C transfer fails (EIO) for ``duration_s``; the chip keeps its configuration."""

    at_s: float = param(ge=0.0, le=MAX_AT_S)
    duration_s: float = param(gt=0.0, le=MAX_DURATION_S)
    device = "imu"


KINDS: dict[str, type] = {
    "lidar_silence": LidarSilence, "lidar_garbage": LidarGarbage, "lidar_desync": LidarDesync,
    "mcu_unplug": McuUnplug, "mcu_corrupt": McuCorrupt, "mcu_version_mismatch": McuVersionMismatch,
    "i2c_errors": I2cErrors,
}
#: faults the robot must stop for (the stack's staleness check trips)
STOPPING_KINDS = ("lidar_silence", "mcu_unplug", "mcu_version_mismatch")


@dataclasses.dataclass(frozen=True)
class Fault:
    kind: str
    spec: Any  # one of the dataclasses above

    @property
    def at_s(self) -> float:
        return float(self.spec.at_s)

    @property
    def duration_s(self) -> float:
        return float(getattr(self.spec, "duration_s", 0.0))

    @property
    def device(self) -> str:
        return str(self.spec.device)

    def as_dict(self) -> dict:
        return {"kind": self.kind, **dataclasses.asdict(self.spec)}


@dataclasses.dataclass(frozen=True)
class FaultPlan:
    faults: tuple[Fault, ...] = ()
    source: str = ""

    def check_within(self, time_limit_s: float) -> None:
        """ConfigError if a fault starts after the mission's time limit (it would never happen)."""
        for i, f in enumerate(self.faults):
            if f.at_s >= time_limit_s:
                raise ConfigError(self.source, f"faults[{i}].at_s",
                                  f"a time before the scenario's time limit ({time_limit_s:g} s)", _show(f.at_s))

    def needs_serial(self) -> int | None:
        """Index of a fault that only a serial link can have (byte corruption), or None."""
        for i, f in enumerate(self.faults):
            if f.kind == "mcu_corrupt":
                return i
        return None


def parse_faults(data: Any, source: str) -> FaultPlan:
    """A FaultPlan from the file's parsed YAML, or a one-line ConfigError."""
    ctx = Context(source)
    if not isinstance(data, dict) or set(data) != {"faults"}:
        got = "a mapping with keys " + ", ".join(map(str, data)) if isinstance(data, dict) else _show(data)
        raise ConfigError(source, "(top level)", "a mapping with one key, faults (a list)", got)
    items = data["faults"]
    if not isinstance(items, list):
        raise ConfigError(source, "faults", "a list of faults", _show(items))
    if len(items) > MAX_FAULTS:
        raise ConfigError(source, "faults", f"at most {MAX_FAULTS} faults", str(len(items)))
    out = []
    for i, item in enumerate(items):
        key = f"faults[{i}]"
        if not isinstance(item, dict):
            raise ConfigError(source, key, "a mapping with a kind and an at_s", _show(item))
        kind = item.get("kind")
        if kind not in KINDS:
            raise ConfigError(source, f"{key}.kind", "one of " + ", ".join(KINDS),
                              "nothing (missing key)" if "kind" not in item else _show(kind))
        spec = load_section(KINDS[kind], {k: v for k, v in item.items() if k != "kind"}, ctx, key)
        out.append(Fault(str(kind), spec))
    by_device: dict[str, list[tuple[int, Fault]]] = {}
    for i, f in enumerate(out):
        by_device.setdefault(f.device, []).append((i, f))
    for lst in by_device.values():
        lst.sort(key=lambda p: p[1].at_s)
        for (i, a), (j, b) in itertools.pairwise(lst):
            if b.at_s < a.at_s + a.duration_s:
                raise ConfigError(source, f"faults[{j}].at_s",
                                  f"a time after faults[{i}] on the same device ends ({a.at_s + a.duration_s:g} s)",
                                  _show(b.at_s))
    return FaultPlan(tuple(out), source)


def load_faults(path: str | pathlib.Path) -> FaultPlan:
    return parse_faults(read_yaml(path), str(path))


# ---------------------------------------------------------------------------------------------
# applying them
# ---------------------------------------------------------------------------------------------
class Devices:
    """What faults act on: the emulators and the fake bus, with the MCU's normal board."""

    def __init__(self, lidar_emu, mcu_emu, smbus, board) -> None:
        self.lidar_emu, self.mcu_emu, self.smbus, self.board = lidar_emu, mcu_emu, smbus, board

    def apply(self, f: Fault) -> None:
        s = f.spec
        if f.kind == "lidar_silence":
            self.lidar_emu.go_silent(None)
        elif f.kind == "lidar_garbage":
            self.lidar_emu.inject_garbage(int(s.bytes))
        elif f.kind == "lidar_desync":
            self.lidar_emu.drop_bytes(int(s.drop_bytes))
        elif f.kind == "mcu_unplug":
            self.mcu_emu.disconnect()
        elif f.kind == "mcu_corrupt":
            self.mcu_emu.faults.flip_tx = self.mcu_emu.faults.flip_rx = float(s.fraction)
        elif f.kind == "mcu_version_mismatch":
            self.mcu_emu.disconnect()
            self.mcu_emu.reconnect(reboot=True, board=dataclasses.replace(
                self.board, protocol_version=int(s.protocol_version)))
        elif f.kind == "i2c_errors":
            self.smbus.unplug(errno.EIO)
        else:  # pragma: no cover - KINDS and this list are kept together
            raise ValueError(f.kind)

    def clear(self, f: Fault) -> None:
        if f.kind == "lidar_silence":
            self.lidar_emu.resume()
        elif f.kind == "mcu_unplug":
            self.mcu_emu.reconnect()
        elif f.kind == "mcu_corrupt":
            self.mcu_emu.faults.flip_tx = self.mcu_emu.faults.flip_rx = 0.0
        elif f.kind == "mcu_version_mismatch":
            self.mcu_emu.disconnect()
            self.mcu_emu.reconnect(reboot=True, board=self.board)
        elif f.kind == "i2c_errors":
            self.smbus.plug(power_cycled=False)


class FaultRunner:
    """Applies a plan's faults at their times (and clears them after their durations) from one
    thread on ``clock`` (a clock with ``wait_until(t, stop)``), its times counted from
    ``origin_s`` on that clock (the mission's start); so are ``applied_at`` and ``cleared_at``.
    ``stop()`` joins it."""

    def __init__(self, plan: FaultPlan, devices: Devices, clock, origin_s: float = 0.0) -> None:
        self.plan, self.devices, self.clock = plan, devices, clock
        self.origin_s = float(origin_s)
        self.applied_at: list[float | None] = [None] * len(plan.faults)
        self.cleared_at: list[float | None] = [None] * len(plan.faults)
        self.errors: list[str] = []
        events = []
        for i, f in enumerate(plan.faults):
            events.append((f.at_s, 0, i))
            if f.duration_s > 0:
                events.append((f.at_s + f.duration_s, 1, i))
        self._events = sorted(events)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> FaultRunner:
        if self._events and self._thread is None:
            self._thread = threading.Thread(target=self._run, name="hil-faults", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
            self._thread = None

    def _run(self) -> None:
        for t, what, i in self._events:
            if not self.clock.wait_until(self.origin_s + t, self._stop):
                return
            self._do(what, i)

    def _do(self, what: int, i: int) -> None:
        f = self.plan.faults[i]
        try:
            # the fault's time is when it starts to be applied: unplugging a pty takes a while, and
            # the driver may notice before the call returns
            t = self.clock.now() - self.origin_s
            if what == 0:
                self.devices.apply(f)
                self.applied_at[i] = t
                log.warning("hil: fault %d applied: %s", i, f.as_dict())
            else:
                self.devices.clear(f)
                self.cleared_at[i] = t
                log.warning("hil: fault %d cleared: %s", i, f.kind)
        except Exception as e:  # an emulator that did not answer: reported, the run goes on
            self.errors.append(f"fault {i} ({f.kind}): {type(e).__name__}: {e}")
            log.error("hil: %s", self.errors[-1])


# ---------------------------------------------------------------------------------------------
# what the robot did
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class _Watch:
    noticed_at: float | None = None
    stopped_at: float | None = None
    resumed_at: float | None = None
    was_stopped: bool = False


class FaultObserver:
    """Per control cycle, ``on_cycle(t, noticed, stopped)`` (``t`` from the mission's start, as
    the runner's times): ``noticed`` maps a device (lidar, motors, imu) to whether the stack sees
    it failed this cycle (for the lidar and the motors: the safety stop's reason names it),
    ``stopped`` is whether the command sent was zero, ``stop_device`` the device the stop's reason
    names (None: none, or the robot is not stopped). ``report()`` gives each fault's figures and checks."""

    def __init__(self, plan: FaultPlan, runner: FaultRunner, *, period_s: float,
                 timeouts_s: dict[str, float], slack_s: float) -> None:
        self.plan, self.runner = plan, runner
        self.period_s = float(period_s)
        self.timeouts_s = dict(timeouts_s)
        self.slack_s = float(slack_s)
        self._w = [_Watch() for _ in plan.faults]

    def on_cycle(self, now: float, noticed: dict[str, bool], stopped: bool,
                 stop_device: str | None = None) -> None:
        for i, f in enumerate(self.plan.faults):
            t_on = self.runner.applied_at[i]
            if t_on is None or now < t_on:
                continue
            w = self._w[i]
            t_off = self.runner.cleared_at[i] if f.duration_s > 0 else t_on
            if w.noticed_at is None and noticed.get(f.device, False) and (
                    t_off is None or now <= t_off + self.timeouts_s.get(f.device, 0.0) + self.slack_s):
                w.noticed_at = now
            # a stop is this fault's only while the stack's reason names its device (a stop for
            # another fault's device meanwhile is that fault's)
            if w.noticed_at is not None and w.stopped_at is None and stopped and stop_device == f.device:
                w.stopped_at = now
            if w.stopped_at is not None and w.resumed_at is None and t_off is not None and now >= t_off:
                if not stopped and not noticed.get(f.device, False):
                    w.resumed_at = now

    def notice_limit_s(self, f: Fault) -> float:
        """How long after a fault the stack may notice it: the device's staleness timeout, one
        cycle (the check runs once per cycle) and the slack a loaded machine needs."""
        return self.timeouts_s.get(f.device, 0.0) + self.period_s + self.slack_s

    def report(self, mission_completed: bool) -> list[dict]:
        out = []
        r2 = _round
        for i, f in enumerate(self.plan.faults):
            w = self._w[i]
            t_on, t_off = self.runner.applied_at[i], self.runner.cleared_at[i]
            d = f.as_dict()
            d.update(applied_at_s=r2(t_on), cleared_at_s=r2(t_off), noticed_at_s=r2(w.noticed_at),
                     stopped_at_s=r2(w.stopped_at), resumed_at_s=r2(w.resumed_at),
                     must_stop=f.kind in STOPPING_KINDS, notice_limit_s=r2(self.notice_limit_s(f)))
            if w.noticed_at is not None and t_on is not None:
                d["notice_after_s"] = r2(w.noticed_at - t_on)
                d["noticed_within_timeout"] = w.noticed_at - t_on <= self.notice_limit_s(f) + 1e-9
            if w.stopped_at is not None and w.noticed_at is not None:
                d["stopped_within_one_cycle"] = w.stopped_at - w.noticed_at <= self.period_s + 1e-6
            if w.resumed_at is not None and t_off is not None:
                d["resume_after_s"] = r2(w.resumed_at - t_off)
            d["mission_completed"] = bool(mission_completed)
            out.append(d)
        return out


def _round(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else round(float(v), 4)


def stopping_ok(report: Sequence[dict]) -> bool:
    """Every fault that must stop the robot did: noticed within its limit, stopped within one
    cycle of noticing, and resumed after it was cleared."""
    return all(d.get("noticed_within_timeout") and d.get("stopped_within_one_cycle")
               and d.get("resumed_at_s") is not None for d in report if d["must_stop"])

