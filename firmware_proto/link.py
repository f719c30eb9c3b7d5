"""The host side of the link to the motor MCU, independent of the transport (serial or CAN).

:class:`HostLink` owns one background thread that receives and dispatches messages, assembles
wheel states, sends heartbeats, watches for silence and reconnects with backoff. On every
(re)connection it redoes the version handshake and pushes the configured parameters before it
allows motion. It reports through a :class:`LinkSink` (the driver): states, link up/down, counts.
"""

from __future__ import annotations

import collections
import logging
import math
import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Iterable, Protocol, Sequence

import numpy as np

from firmware_proto.catalog import (
    BLOCKING_FAULTS,
    FAULTS,
    WHEEL_MESSAGES,
    catalog,
    fault_names,
    fault_signals,
)
from robotnav.core.clock import Clock
from robotnav.core.types import WheelState

log = logging.getLogger(__name__)

WHEEL_CMD_MAX_RADPS = 40.955  # the WHEEL_CMD field range (14 bits of 0.005 rad/s)


class LinkDown(Exception):
    """The transport is gone (port unplugged, bus off, device silent)."""


class HandshakeError(Exception):
    """The device answered wrongly during the handshake (message is user-facing)."""


class VersionMismatch(HandshakeError):
    def __init__(self, host: int, device: int) -> None:
        super().__init__(f"motor controller speaks protocol version {device}, this host speaks {host}")
        self.host, self.device = host, device


class Transport(ABC):
    """Moves catalogue messages ``(code, payload)`` to and from one MCU."""

    name = "transport"

    @abstractmethod
    def connect(self) -> None:
        """Open the port or bus; raise LinkDown if it cannot be opened."""

    @abstractmethod
    def disconnect(self) -> None:
        """Close (idempotent; never raises). The link reconnects after this."""

    def release(self) -> None:
        """Close for good: the end of the session (idempotent; never raises). A transport that
        holds the device across reconnects gives it up here."""
        self.disconnect()

    @abstractmethod
    def send(self, messages: Sequence[tuple[int, bytes]]) -> None:
        """Send messages (one serial frame, or one CAN frame each); raise LinkDown if gone."""

    @abstractmethod
    def receive(self, timeout_s: float) -> list[tuple[int, bytes]]:
        """Messages received within ``timeout_s`` (possibly none); raise LinkDown if gone."""

    def threads(self) -> list[threading.Thread]:
        """The transport's own threads (for CPU accounting)."""
        return []


class LinkSink(Protocol):
    def publish_state(self, state: WheelState) -> bool: ...
    def set_failure(self, reason: str | None) -> None: ...
    def count(self, name: str, n: int = 1) -> None: ...


@dataclass(frozen=True)
class LinkSettings:
    counts_per_rev: int
    watchdog_s: float = 0.2
    state_rate_hz: float = 100.0
    heartbeat_period_s: float = 0.05
    link_timeout_s: float = 0.1
    handshake_timeout_s: float = 0.5
    reconnect_initial_s: float = 0.05
    reconnect_max_s: float = 2.0
    pid_gains: tuple[float, float, float] | None = None  # (kp, ki, kd); None keeps the MCU's


@dataclass(frozen=True)
class McuStatus:
    stamp: float
    faults: frozenset[str]
    mode: str
    battery_v: float
    last_cmd_seq: int
    rx_errors: int
    watchdog_trips: int


@dataclass(frozen=True)
class McuVersion:
    protocol: int
    firmware: str
    hw_rev: int
    node_id: int


class McuClock:
    """Maps the MCU's wrapping microsecond clock to host time: offset = windowed min of
    (receive time - MCU time), so stamps carry the MCU's sampling instants without the link's
    jitter, and never lie in the future."""

    def __init__(self, window_s: float = 2.0) -> None:
        self.window_s = window_s
        self.reset()

    def reset(self) -> None:
        self._last_raw: int | None = None
        self._wraps = 0
        self._mins: collections.deque[tuple[float, float]] = collections.deque()

    def to_host(self, mcu_us: int, rx_time: float) -> float:
        if self._last_raw is not None and mcu_us < self._last_raw and self._last_raw - mcu_us > 1 << 31:
            self._wraps += 1
        self._last_raw = mcu_us
        t_mcu = (self._wraps * (1 << 32) + mcu_us) * 1e-6
        off = rx_time - t_mcu
        q = self._mins
        while q and q[-1][1] >= off:
            q.pop()
        q.append((rx_time, off))
        while q[0][0] < rx_time - self.window_s:
            q.popleft()
        return t_mcu + q[0][1]


class EncoderTracker:
    """Unwraps the 32-bit encoder counts to int64 and keeps them continuous across sessions:
    after a reconnect (the MCU may have rebooted) the first sample continues from the last."""

    def __init__(self) -> None:
        self._total: np.ndarray | None = None
        self._last_raw: np.ndarray | None = None

    def new_session(self) -> None:
        self._last_raw = None

    def update(self, raw: np.ndarray) -> np.ndarray:
        raw = raw.astype(np.int64)
        if self._total is None:
            self._total = raw.copy()
        elif self._last_raw is not None:
            delta = ((raw - self._last_raw + (1 << 31)) % (1 << 32)) - (1 << 31)
            self._total = self._total + delta
        self._last_raw = raw
        return self._total.copy()


class HostLink:
    """One MCU session manager: handshake, dispatch, heartbeat, watchdog of the link, reconnect."""

    def __init__(self, transport: Transport, sink: LinkSink, clock: Clock, settings: LinkSettings) -> None:
        self.transport = transport
        self.sink = sink
        self.clock = clock
        self.settings = settings
        self.cat = catalog()
        self._c = {name: self.cat.code(name) for name in self.cat.names()}
        self._wheel_codes = {self._c[n]: i for i, n in enumerate(WHEEL_MESSAGES)}
        self._lock = threading.Lock()  # guards sending and the session state below
        self._cond = threading.Condition(threading.Lock())  # acks, version
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._up = False
        self._down_reason: str | None = "not connected"
        self._fault_reason: str | None = None
        self._send_failed: str | None = None
        self._cmd_seq = 0
        self._hb = 0
        self._token = 0
        self._last_tx = -math.inf
        self._last_rx = -math.inf
        self._version: McuVersion | None = None
        self._status: McuStatus | None = None
        self._acks: dict[int, dict] = {}
        self._pending: list[tuple[int, int, float] | None] = [None] * 4  # per wheel: (sample, count, speed)
        self._mcu_clock = McuClock()
        self._encoders = EncoderTracker()
        self._prev_faults: frozenset[str] | None = None  # None: no status yet this session
        self._prev_rx_errors: int | None = None
        self.events: collections.deque[tuple[float, str, str]] = collections.deque(maxlen=256)

    # lifecycle -----------------------------------------------------------------------------
    def start(self) -> None:
        """Connect and handshake in the caller's thread (errors propagate), then run."""
        self._stop.clear()
        try:
            self.transport.connect()
            self._handshake()
        except BaseException:
            self.transport.release()
            raise
        self._thread = threading.Thread(target=self._run, name=f"mcu-link {self.transport.name}", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the motors if the link is up, stop and join the thread, close the transport."""
        if self._up:
            try:
                self.stop_motors()
            except Exception:  # closing must not raise for a vanished device
                log.debug("stop on close failed", exc_info=True)
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.transport.release()
        self._up = False

    @property
    def up(self) -> bool:
        return self._up

    def threads(self) -> list[threading.Thread]:
        return ([self._thread] if self._thread is not None else []) + self.transport.threads()

    # commands (any thread) -----------------------------------------------------------------
    def command(self, wheel_speeds_radps: np.ndarray) -> bool:
        """Send a wheel speed command; False (and counted) if the link is not up."""
        w = np.clip(wheel_speeds_radps, -WHEEL_CMD_MAX_RADPS, WHEEL_CMD_MAX_RADPS)
        with self._lock:
            seq = self._cmd_seq = (self._cmd_seq + 1) & 0xFF
        payload = self.cat.encode("WHEEL_CMD", {"seq": seq, "fl_radps": w[0], "fr_radps": w[1],
                                                "rl_radps": w[2], "rr_radps": w[3]})
        return self._send_if_up([(self._c["WHEEL_CMD"], payload)], "commands_while_down")

    def stop_motors(self) -> bool:
        with self._lock:
            seq = self._cmd_seq = (self._cmd_seq + 1) & 0xFF
        return self._send_if_up([(self._c["STOP"], bytes([seq]))], "stops_while_down")

    def estop(self, reason: str = "host") -> bool:
        """Emergency stop: latches on the MCU until ``clear_faults({"estop"})``. Sent even if the
        link is not known to be up (it may still reach the MCU)."""
        code = self.cat.estop_reasons[reason]
        try:
            self._send([(self._c["ESTOP"], bytes([code]))])
            return True
        except LinkDown as e:
            self._note_send_failure(str(e))
            return False

    def clear_faults(self, names: Iterable[str] | None = None) -> bool:
        """Clear latched faults (all by default); motion resumes only with a new command."""
        sig = fault_signals(FAULTS if names is None else names)
        return self._send_if_up([(self._c["CLEAR_FAULT"], self.cat.encode("CLEAR_FAULT", sig))],
                                "clears_while_down")

    def set_param(self, name: str, value: int, timeout_s: float = 0.5) -> int:
        """Set an MCU parameter (raw units); the value in effect. HandshakeError if refused,
        LinkDown if unanswered. Must not be called from the link thread."""
        return self._param(name, value, timeout_s, pump=False)

    def status(self) -> McuStatus | None:
        return self._status

    def version(self) -> McuVersion | None:
        return self._version

    # internals: sending --------------------------------------------------------------------
    def _send(self, messages) -> None:
        with self._lock:
            self.transport.send(messages)
            self._last_tx = self.clock.now()

    def _send_if_up(self, messages, counter: str) -> bool:
        if not self._up:
            self.sink.count(counter)
            return False
        try:
            self._send(messages)
            return True
        except LinkDown as e:
            self._note_send_failure(str(e))
            return False

    def _note_send_failure(self, reason: str) -> None:
        """Report at once; the link thread reconnects."""
        self._send_failed = reason
        if self._up:
            self._go_down(f"send failed: {reason}", disconnect=False)

    # internals: the thread -----------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            if not self._up:
                self._reconnect()
                continue
            try:
                self._pump_once(0.01)
                now = self.clock.now()
                if self._send_failed is not None:
                    raise LinkDown(f"send failed: {self._send_failed}")
                if now - self._last_rx > self.settings.link_timeout_s:
                    raise LinkDown(f"no data from the motor controller for {now - self._last_rx:.3f} s")
                if now - self._last_tx >= self.settings.heartbeat_period_s:
                    self._hb = (self._hb + 1) & 0xFF
                    self._send([(self._c["HEARTBEAT"], bytes([self._hb]))])
            except LinkDown as e:
                self._go_down(str(e))
            except Exception as e:  # a bug or an unexpected device answer: report, never die silently
                log.exception("motors: link thread error")
                self._go_down(f"{type(e).__name__}: {e}")

    def _go_down(self, reason: str, disconnect: bool = True) -> None:
        with self._lock:
            was_up, self._up = self._up, False
            self._down_reason = f"link down: {reason}"
        if was_up:
            self.events.append((self.clock.now(), "down", reason))
            self.sink.count("link_downs")
            log.warning("motors: link down (%s): %s", self.transport.name, reason)
        self._update_health()
        if disconnect:
            self.transport.disconnect()

    def _reconnect(self) -> None:
        s = self.settings
        delay = s.reconnect_initial_s
        self.transport.disconnect()
        while not self._stop.is_set():
            if self._stop.wait(delay):
                return
            try:
                self.transport.connect()
                self._handshake()
                self.sink.count("reconnects")
                self.events.append((self.clock.now(), "up", "reconnected"))
                log.info("motors: link up again (%s)", self.transport.name)
                return
            except (LinkDown, HandshakeError) as e:
                self.transport.disconnect()
                with self._lock:
                    self._down_reason = f"link down: {e} (reconnecting)"
                self._update_health()
                self.sink.count("reconnect_attempts")
            delay = min(delay * 2, s.reconnect_max_s)

    def _handshake(self) -> None:
        """Version check, parameters, stop; then motion is allowed. Raises LinkDown/HandshakeError."""
        s = self.settings
        self._pending = [None] * 4
        self._mcu_clock.reset()
        self._encoders.new_session()
        self._prev_rx_errors = None
        self._prev_faults = None
        self._send_failed = None
        with self._cond:
            self._version = None
            self._acks.clear()
        deadline = self.clock.now() + s.handshake_timeout_s
        next_hello = -math.inf
        while self._version is None:
            now = self.clock.now()
            if now >= deadline:
                raise LinkDown(f"no answer from the motor controller on {self.transport.name} "
                               f"within {s.handshake_timeout_s:g} s (powered? right port and baud?)")
            if now >= next_hello:
                self._send([(self._c["HELLO"], bytes([self.cat.protocol_version]))])
                next_hello = now + 0.1
            self._pump_once(0.01)
        if self._version.protocol != self.cat.protocol_version:
            raise VersionMismatch(self.cat.protocol_version, self._version.protocol)
        params = {"watchdog_ms": int(round(s.watchdog_s * 1000)),
                  "counts_per_rev": int(s.counts_per_rev),
                  "state_period_ms": int(round(1000.0 / s.state_rate_hz))}
        if s.pid_gains is not None:
            for name, g in zip(("pid_kp", "pid_ki", "pid_kd"), s.pid_gains, strict=True):
                params[name] = int(round(g * 65536))
        for name, value in params.items():
            self._param(name, value, s.handshake_timeout_s, pump=True)
        with self._lock:
            seq = self._cmd_seq = (self._cmd_seq + 1) & 0xFF
        self._send([(self._c["STOP"], bytes([seq]))])
        self._last_rx = self.clock.now()
        with self._lock:
            self._up = True
            self._down_reason = None
        self._update_health()

    def _param(self, name: str, value: int, timeout_s: float, pump: bool) -> int:
        pid = self.cat.param_ids[name]
        with self._cond:
            self._token = token = (self._token + 1) & 0xFF
            self._acks.pop(token, None)
        payload = self.cat.encode("PARAM_SET", {"param_id": pid, "token": token, "value": int(value)})
        self._send([(self._c["PARAM_SET"], payload)])
        deadline = self.clock.now() + timeout_s
        while True:
            with self._cond:
                ack = self._acks.pop(token, None)
                if ack is None and not pump:
                    self._cond.wait(timeout=0.01)
                    ack = self._acks.pop(token, None)
            if ack is not None:
                break
            if self.clock.now() >= deadline:
                raise LinkDown(f"no answer to setting {name} within {timeout_s:g} s")
            if pump:
                self._pump_once(0.01)
        result = self.cat.results.get(int(ack["result"]), f"result {ack['result']}")
        if result != "ok" or int(ack["param_id"]) != pid:
            raise HandshakeError(f"motor controller refused {name}={value}: {result}")
        return int(ack["value"])

    # internals: receiving ------------------------------------------------------------------
    def _pump_once(self, timeout_s: float) -> None:
        msgs = self.transport.receive(timeout_s)
        if not msgs:
            return
        now = self.clock.now()
        self._last_rx = now
        for code, payload in msgs:
            self._dispatch(code, payload, now)

    def _dispatch(self, code: int, payload: bytes, now: float) -> None:
        try:
            sig = self.cat.decode(code, payload)
        except ValueError:
            self.sink.count("bad_messages")
            return
        wheel = self._wheel_codes.get(code)
        if wheel is not None:
            self._pending[wheel] = (int(sig["sample"]), int(sig["count"]), float(sig["speed_radps"]))
            return
        name = self.cat.name(code)
        if name == "WHEEL_TIME":
            self._complete_state(int(sig["sample"]), int(sig["mcu_time_us"]), now)
        elif name == "STATUS":
            self._on_status(sig, now)
        elif name == "VERSION_INFO":
            with self._cond:
                self._version = McuVersion(
                    protocol=int(sig["protocol_version"]),
                    firmware=f"{sig['fw_major']}.{sig['fw_minor']}.{sig['fw_patch']}",
                    hw_rev=int(sig["hw_rev"]), node_id=int(sig["node_id"]))
                self._cond.notify_all()
        elif name == "PARAM_ACK":
            with self._cond:
                self._acks[int(sig["token"])] = sig
                self._cond.notify_all()
        else:
            self.sink.count("unexpected_messages")

    def _complete_state(self, sample: int, mcu_us: int, now: float) -> None:
        pending, self._pending = self._pending, [None] * 4
        parts = [p for p in pending if p is not None and p[0] == sample]
        if len(parts) != len(pending):
            self.sink.count("incomplete_states")
            return
        if not self._up:
            return
        raw = np.array([p[1] for p in parts], dtype=np.int64)
        counts = self._encoders.update(raw)
        stamp = self._mcu_clock.to_host(mcu_us, now)
        self.sink.publish_state(WheelState(stamp=stamp, encoder_counts=counts,
                                           wheel_speeds_radps=np.array([p[2] for p in parts])))

    def _on_status(self, sig: dict, now: float) -> None:
        faults = fault_names(sig)
        st = McuStatus(stamp=now, faults=faults, mode=self.cat.modes.get(int(sig["mode"]), str(sig["mode"])),
                       battery_v=float(sig["battery_v"]), last_cmd_seq=int(sig["last_cmd_seq"]),
                       rx_errors=int(sig["rx_errors"]), watchdog_trips=int(sig["watchdog_trips"]))
        self._status = st
        if self._prev_faults is not None and "watchdog" in faults and "watchdog" not in self._prev_faults:
            self.sink.count("mcu_watchdog_trips")
            log.warning("motors: the MCU's watchdog stopped the motors (commands stopped arriving)")
        self._prev_faults = faults
        if self._prev_rx_errors is not None:
            self.sink.count("mcu_rx_errors", (st.rx_errors - self._prev_rx_errors) & 0xFF)
        self._prev_rx_errors = st.rx_errors
        blocking = sorted(faults & BLOCKING_FAULTS)
        reason = f"motor controller fault: {', '.join(blocking)}" if blocking else None
        if reason != self._fault_reason:
            self._fault_reason = reason
            self._update_health()

    def _update_health(self) -> None:
        self.sink.set_failure(self._down_reason or self._fault_reason)


def cpu_seconds(thread: threading.Thread) -> float | None:
    """CPU time consumed so far by a live thread (Linux/Unix), or None."""
    if thread.ident is None:  # not started
        return None
    try:
        return time.clock_gettime(time.pthread_getcpuclockid(thread.ident))
    except (AttributeError, OSError, TypeError, ProcessLookupError):
        return None


def total_cpu_seconds(threads: Sequence[threading.Thread]) -> float:
    """Summed CPU time of the live threads among ``threads``."""
    return sum(c for c in (cpu_seconds(t) for t in threads if t.is_alive()) if c is not None)
