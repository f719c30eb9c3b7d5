"""What the serial and the CAN motor-MCU drivers share: their common config keys and the glue
between :class:`drivers.base.MotorController` and :class:`firmware_proto.link.HostLink`.

A backend only provides its transport (``_make_transport``). Opening connects, checks the protocol
version (a mismatch raises :class:`ProtocolVersionMismatch` naming both versions) and pushes the
watchdog, counts-per-revolution and state rate to the MCU before any motion.

The open is sized for a loaded Raspberry Pi: each handshake waits ``handshake_timeout_s`` (2 s) for
the MCU, and an unanswered one is retried ``open_attempts`` times with a doubling pause (from
``reconnect_initial_s``). The log says how long the MCU took to answer, or how long the driver
waited in all before giving up. A port held by another process is not retried: it is
:class:`drivers.devlock.DeviceBusy` at once (exit status 2).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import Iterable

import numpy as np

from drivers.base import DriverDeps, MotorController
from drivers.devlock import DeviceBusy
from firmware_proto.link import (
    WHEEL_CMD_MAX_RADPS,
    HandshakeError,
    HostLink,
    LinkDown,
    LinkSettings,
    McuStatus,
    McuVersion,
    Transport,
    VersionMismatch,
    total_cpu_seconds,
)
from robotnav.core.configschema import Invalid, param
from robotnav.core.errors import DeviceError, ProtocolVersionMismatch
from robotnav.core.types import DeviceInfo, WheelState

log = logging.getLogger(__name__)


class PortBusy(LinkDown):
    """The transport's port is held by another process: a transport raises it from ``connect``
    (the link thread retries it like any lost link; an open reports it at once)."""

    def __init__(self, busy: DeviceBusy) -> None:
        super().__init__(str(busy))
        self.busy = busy


@dataclasses.dataclass(frozen=True)
class McuLinkParams:
    """Config keys common to every motor-MCU transport."""

    watchdog_s: float = param(0.2, ge=0.02, le=5.0, doc="MCU stops the motors after this silence")
    state_rate_hz: float = param(100.0, ge=50.0, le=100.0, doc="wheel state report rate")
    heartbeat_hz: float = param(20.0, ge=0.4, le=1000)
    link_timeout_s: float = param(0.1, ge=0.005, le=10.0, doc="no data for this long: link down")
    handshake_timeout_s: float = param(2.0, ge=0.01, le=30.0, doc="wait this long for the MCU to answer a handshake")
    open_attempts: int = param(3, ge=1, le=20, doc="handshakes tried at open before giving up")
    reconnect_initial_s: float = param(0.05, ge=0.001, le=60.0)
    reconnect_max_s: float = param(2.0, ge=0.001, le=600.0)

    def check(self) -> None:
        if 1.0 / self.heartbeat_hz > self.watchdog_s / 2:
            raise Invalid("heartbeat_hz", f"a number >= {2 / self.watchdog_s:g} (two heartbeats per watchdog_s)",
                          self.heartbeat_hz)
        if self.reconnect_max_s < self.reconnect_initial_s:
            raise Invalid("reconnect_max_s", f"a number >= reconnect_initial_s ({self.reconnect_initial_s:g})",
                          self.reconnect_max_s)


class McuDriver(MotorController):
    """A motor controller reached through firmware_proto over some transport."""

    def __init__(self, params: McuLinkParams, deps: DriverDeps) -> None:
        clock = deps.clock
        max_wheel_speed_radps = 30.0 if deps.max_wheel_speed_radps is None else deps.max_wheel_speed_radps
        counts_per_rev = 1320 if deps.counts_per_rev is None else deps.counts_per_rev
        self.deps = deps
        if max_wheel_speed_radps > WHEEL_CMD_MAX_RADPS:
            log.warning("motors: max_wheel_speed_radps %.3g exceeds the protocol's %.3g; using %.3g",
                        max_wheel_speed_radps, WHEEL_CMD_MAX_RADPS, WHEEL_CMD_MAX_RADPS)
            max_wheel_speed_radps = WHEEL_CMD_MAX_RADPS
        super().__init__(clock, max_wheel_speed_radps, deps.stale_or(params.link_timeout_s))
        self.params = params
        self.counts_per_rev = int(counts_per_rev)
        self._failure = "not connected"
        self.open_wait_s: float | None = None  # how long the MCU took to answer at open
        self.open_attempts_used = 0
        self.link = HostLink(self._make_transport(), _Sink(self), clock, LinkSettings(
            counts_per_rev=self.counts_per_rev, watchdog_s=params.watchdog_s,
            state_rate_hz=params.state_rate_hz, heartbeat_period_s=1.0 / params.heartbeat_hz,
            link_timeout_s=params.link_timeout_s, handshake_timeout_s=params.handshake_timeout_s,
            reconnect_initial_s=params.reconnect_initial_s, reconnect_max_s=params.reconnect_max_s))

    def _make_transport(self) -> Transport:
        raise NotImplementedError

    # lifecycle -----------------------------------------------------------------------------
    def _open(self) -> None:
        p = self.params
        t_start = time.monotonic()  # a duration to report, not a schedule
        delay = p.reconnect_initial_s
        for attempt in range(1, p.open_attempts + 1):
            try:
                self.link.start()
                break
            except VersionMismatch as e:
                raise ProtocolVersionMismatch(e.host, e.device) from None
            except PortBusy as e:
                raise e.busy from None
            except (LinkDown, HandshakeError) as e:
                waited = time.monotonic() - t_start
                if attempt == p.open_attempts:
                    raise DeviceError(f"motors: {e} ({attempt} attempt{'s' if attempt > 1 else ''} "
                                      f"over {waited:.2f} s)") from None
                log.warning("motors: %s (attempt %d of %d, %.2f s so far); retrying in %.2f s",
                            e, attempt, p.open_attempts, waited, delay)
                time.sleep(delay)
                delay = min(2 * delay, p.reconnect_max_s)
        self.open_wait_s = time.monotonic() - t_start
        self.open_attempts_used = attempt
        log.info("motors: motor controller answered on %s in %.2f s (attempt %d of %d)",
                 self.link.transport.name, self.open_wait_s, attempt, p.open_attempts)

    def _close(self) -> None:
        self.link.close()
        with self._lock:  # not a failure worth a warning: the owner closed it
            self._failure = "closed"

    # MotorController hooks -----------------------------------------------------------------
    def _send_command(self, wheel_speeds_radps: np.ndarray) -> None:
        self.link.command(wheel_speeds_radps)

    def _send_stop(self) -> None:
        self.link.stop_motors()

    # the MCU's extras ----------------------------------------------------------------------
    def estop(self, reason: str = "host") -> bool:
        """Emergency stop; latches on the MCU until ``clear_faults(["estop"])``."""
        self.count("estops")
        return self.link.estop(reason)

    def clear_faults(self, names: Iterable[str] | None = None) -> bool:
        return self.link.clear_faults(names)

    def set_param(self, name: str, value: int, timeout_s: float = 0.5) -> int:
        """Set an MCU parameter in raw units (see firmware_proto/README.md); the value in effect."""
        try:
            return self.link.set_param(name, value, timeout_s)
        except (LinkDown, HandshakeError) as e:
            raise DeviceError(f"motors: {e}") from None

    def status(self) -> McuStatus | None:
        return self.link.status()

    def version(self) -> McuVersion | None:
        return self.link.version()

    def device_info(self) -> DeviceInfo:
        v = self.link.version()
        if v is None:
            return DeviceInfo(model="robotnav motor MCU")
        return DeviceInfo(model=f"robotnav motor MCU (protocol {v.protocol}, node {v.node_id})",
                          firmware=v.firmware, hardware=f"rev {v.hw_rev}")

    def link_events(self) -> list[tuple[float, str, str]]:
        """(time, "down"|"up", reason), oldest first."""
        return list(self.link.events)

    def cpu_seconds(self) -> float:
        """CPU time used so far by the driver's own threads (reader, heartbeat, notifier)."""
        return total_cpu_seconds(self.link.threads())


class _Sink:
    """HostLink → MotorController."""

    def __init__(self, driver: McuDriver) -> None:
        self._d = driver

    def publish_state(self, state: WheelState) -> bool:
        return self._d._publish_state(state)

    def set_failure(self, reason: str | None) -> None:
        if reason is None:
            self._d.mark_ok()
        else:
            self._d.mark_failed(reason)

    def count(self, name: str, n: int = 1) -> None:
        if n:
            self._d.count(name, n)
