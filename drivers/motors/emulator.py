"""An emulator of the motor MCU: the firmware's contract behind a real pseudo-terminal or a CAN bus.

:class:`McuFirmware` is the contract of ``firmware_proto/README.md`` (wheel-speed PI loops, a motor
model with lag, encoders, the watchdog, the e-stop latch, status, version, parameters). It runs on
logical time: every call advances the model in 1 ms steps to the time given, so a late emulator
thread still trips the watchdog and samples the wheels at the right instants.
:class:`SerialEmulator` speaks the serial framing on a pty (raw mode), paced like a UART of the given
baud rate; :class:`CanEmulator` speaks the CAN mapping on a python-can bus (``virtual`` in tests).
Both inject faults (:class:`LinkFaults`) and run in a thread whose ``stop()`` joins it. The
emulator is "hardware": it uses the real monotonic clock.

Run ``python -m drivers.motors.emulator`` for a pty to point ``robotnav probe motors`` at.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import math
import os
import queue
import random
import select
import shutil
import signal
import sys
import tempfile
import threading
import time
import tty
from typing import TYPE_CHECKING

import numpy as np

from firmware_proto.catalog import FAULTS, LATCHED_FAULTS, WHEEL_MESSAGES, catalog, fault_names
from firmware_proto.framing import Deframer, encode_frame
from firmware_proto.link import cpu_seconds

if TYPE_CHECKING:
    import can  # imported when a CAN emulator is set up

TWO_PI = 2.0 * math.pi
SPEED_LIMIT_RADPS = 65.534  # WHEEL_* speed field range
PARAM_RANGES = {"pid_kp": (0, 100 << 16), "pid_ki": (0, 1000 << 16), "pid_kd": (0, 10 << 16),
                "watchdog_ms": (20, 5000), "counts_per_rev": (1, 1_000_000), "state_period_ms": (10, 20)}
UNDERVOLTAGE_V, RECOVER_V = 10.5, 11.0


@dataclasses.dataclass(frozen=True)
class BoardConfig:
    """The emulated board and its motors."""

    node_id: int = 0
    protocol_version: int | None = None  # None: the catalogue's (set another to test a mismatch)
    firmware: tuple[int, int, int] = (1, 0, 0)
    hw_rev: int = 1
    counts_per_rev: int = 1320
    watchdog_ms: int = 200
    state_period_ms: int = 10
    status_period_s: float = 0.1
    no_load_radps: float = 40.0  # wheel speed at full duty
    motor_tau_s: float = 0.04  # mechanical time constant (the lag)
    brake_tau_s: float = 0.01  # e-stop / fault: drive off, windings shorted
    pid_q16: tuple[int, int, int] = (3277, 81920, 0)  # kp 0.05 duty/(rad/s), ki 1.25, kd 0
    battery_v: float = 12.0
    step_s: float = 0.001
    # wiring faults (the wheel test finds them): drive output k turns wheel motor_ports[k] (a
    # motor plugged into another wheel's port; its encoder stays with its wheel), and a reversed
    # output turns its wheel backwards (motor leads swapped). Encoders are in WHEEL_ORDER.
    motor_ports: tuple[int, int, int, int] = (0, 1, 2, 3)
    motor_reversed: tuple[bool, bool, bool, bool] = (False, False, False, False)

    def __post_init__(self) -> None:
        if sorted(self.motor_ports) != [0, 1, 2, 3] or len(self.motor_reversed) != 4:
            raise ValueError("motor_ports: a permutation of 0..3; motor_reversed: 4 flags")


class McuFirmware:
    """The firmware's contract on logical time. Thread-safe (one lock)."""

    def __init__(self, board: BoardConfig | None = None, now: float | None = None) -> None:
        self.board = b = board or BoardConfig()
        self.cat = catalog()
        self._lock = threading.RLock()
        t = time.monotonic() if now is None else now
        self.t0 = self.t = t
        self.params = {"pid_kp": b.pid_q16[0], "pid_ki": b.pid_q16[1], "pid_kd": b.pid_q16[2],
                       "watchdog_ms": b.watchdog_ms, "counts_per_rev": b.counts_per_rev,
                       "state_period_ms": b.state_period_ms}
        self.setpoint = np.zeros(4)
        self.omega = np.zeros(4)
        self.angle = np.zeros(4)
        self._integ = np.zeros(4)
        self._prev_e = np.zeros(4)
        self._at_rest = True  # wheels stopped with a zero setpoint: the model has nothing to do
        self.faults: set[str] = set()
        self.battery_v = b.battery_v
        self.last_feed = t
        self.cmd_t = t
        self.last_cmd_seq = 0
        self.rx_errors = 0
        self.watchdog_trips = 0
        self.refused_commands = 0
        self._sample = 0
        self._next_sample = t + b.state_period_ms / 1000.0
        self._next_status = t
        self._outbox: list[list[tuple[int, bytes]]] = []
        # what the "hardware" did, for tests
        self.applied: collections.deque[tuple[float, int, tuple[float, ...]]] = collections.deque(maxlen=4096)
        self.stop_times: collections.deque[float] = collections.deque(maxlen=256)  # STOP frames received
        self.hellos = 0  # HELLOs received (handshake attempts)
        self.samples: collections.deque[tuple[float, int, tuple[int, ...], tuple[float, ...]]] = \
            collections.deque(maxlen=4096)
        self.trip_times: list[float] = []
        self.stopped_times: list[float] = []  # when all wheels fell below 5 % of no-load after a trip
        self._watch_stop = False
        self._miswired = b.motor_ports != (0, 1, 2, 3) or any(b.motor_reversed)
        self._c = {n: self.cat.code(n) for n in self.cat.names()}
        self._version = (b.protocol_version if b.protocol_version is not None else self.cat.protocol_version)

    def rebooted(self, board: BoardConfig | None = None) -> McuFirmware:
        """The same board after a power cycle (``board``: flashed with another configuration)."""
        return type(self)(board or self.board)

    # host messages ---------------------------------------------------------------------------
    def handle(self, code: int, payload: bytes, now: float) -> None:
        with self._lock:
            self._advance(now)
            try:
                sig = self.cat.decode(code, payload)
                name = self.cat.name(code)
            except (ValueError, KeyError):
                self.rx_errors += 1
                return
            getattr(self, f"_on_{name.lower()}", self._on_unexpected)(sig, now)

    def note_rx_error(self, n: int = 1) -> None:
        with self._lock:
            self.rx_errors += n

    def _feed(self, now: float) -> None:
        self.last_feed = now

    def _on_unexpected(self, sig, now) -> None:
        self.rx_errors += 1

    def _on_estop(self, sig, now) -> None:
        self.faults.add("estop")
        self.setpoint[:] = 0.0

    def _on_stop(self, sig, now) -> None:
        self.stop_times.append(now)
        self._feed(now)
        self.setpoint[:] = 0.0
        self.cmd_t = now
        self.last_cmd_seq = int(sig["seq"])
        self.faults.discard("watchdog")

    def _on_wheel_cmd(self, sig, now) -> None:
        self._feed(now)
        self.last_cmd_seq = int(sig["seq"])
        self.faults.discard("watchdog")
        if self.faults & (LATCHED_FAULTS | {"undervoltage"}):
            self.refused_commands += 1
            return
        w = (sig["fl_radps"], sig["fr_radps"], sig["rl_radps"], sig["rr_radps"])
        self.setpoint[:] = w
        self._at_rest = False
        self.cmd_t = now
        self.applied.append((now, int(sig["seq"]), tuple(float(x) for x in w)))

    def _on_heartbeat(self, sig, now) -> None:
        self._feed(now)

    def _on_clear_fault(self, sig, now) -> None:
        for f in fault_names(sig, prefix="clear_"):
            if f != "undervoltage" or self.battery_v >= RECOVER_V:
                self.faults.discard(f)

    def _on_hello(self, sig, now) -> None:
        self.hellos += 1
        fw = self.board.firmware
        self._send_now("VERSION_INFO", {"protocol_version": self._version, "fw_major": fw[0],
                                        "fw_minor": fw[1], "fw_patch": fw[2],
                                        "hw_rev": self.board.hw_rev, "node_id": self.board.node_id})

    def _on_param_set(self, sig, now) -> None:
        pid, value = int(sig["param_id"]), int(sig["value"])
        names = {v: k for k, v in self.cat.param_ids.items()}
        name = names.get(pid)
        if name is None:
            result = "unknown_param"
        elif not PARAM_RANGES[name][0] <= value <= PARAM_RANGES[name][1]:
            result = "out_of_range"
        elif name == "counts_per_rev" and np.any(np.abs(self.omega) > 0.05):
            result = "refused_while_moving"
        else:
            result = "ok"
            if name == "counts_per_rev" and value != self.params[name]:
                self.angle[:] = 0.0  # counts restart with a new scale
            self.params[name] = value
        self._send_now("PARAM_ACK", {"param_id": pid, "token": int(sig["token"]),
                                     "result": self.cat.result_codes[result],
                                     "value": self.params.get(name, 0) if name else 0})

    def _send_now(self, name: str, signals: dict) -> None:
        self._outbox.append([(self._c[name], self.cat.encode(name, signals))])

    # fault injection -----------------------------------------------------------------------
    def inject_fault(self, name: str) -> None:
        """Latch a fault (overcurrent, driver, encoder, estop) as the hardware would."""
        if name not in FAULTS:
            raise ValueError(f"unknown fault {name!r}")
        with self._lock:
            self.faults.add(name)
            self.setpoint[:] = 0.0

    def set_battery(self, volts: float) -> None:
        with self._lock:
            self.battery_v = float(volts)

    # time ----------------------------------------------------------------------------------
    def advance(self, now: float) -> None:
        with self._lock:
            self._advance(now)

    def take_output(self) -> list[list[tuple[int, bytes]]]:
        """Message groups to transmit (a wheel sample is one group), oldest first."""
        with self._lock:
            out, self._outbox = self._outbox, []
            return out

    def snapshot(self) -> dict:
        with self._lock:
            return {"setpoint": self.setpoint.copy(), "omega": self.omega.copy(),
                    "counts": self._counts(), "faults": set(self.faults), "t": self.t}

    def _counts(self) -> np.ndarray:
        return np.floor(self.angle / TWO_PI * self.params["counts_per_rev"]).astype(np.int64)

    def _drive_enabled(self) -> bool:
        return not (self.faults & (LATCHED_FAULTS | {"undervoltage"}))

    def _advance(self, now: float) -> None:
        b = self.board
        dt = b.step_s
        while self.t + dt <= now:
            t = self.t + dt
            self._check_watchdog(t)
            self._step(dt)
            self.t = t
            if self._watch_stop and np.all(np.abs(self.omega) < 0.05 * b.no_load_radps):
                self.stopped_times.append(t)
                self._watch_stop = False
            if t >= self._next_sample:
                self._emit_sample(t)
                self._next_sample += self.params["state_period_ms"] / 1000.0
                if self._next_sample <= t:  # far behind: do not burst
                    self._next_sample = t + self.params["state_period_ms"] / 1000.0
            if t >= self._next_status:
                self._emit_status()
                self._next_status = max(self._next_status + b.status_period_s, t)

    def _check_watchdog(self, t: float) -> None:
        wd = self.params["watchdog_ms"] / 1000.0
        if self.battery_v < UNDERVOLTAGE_V:
            self.faults.add("undervoltage")
        elif self.battery_v >= RECOVER_V:
            self.faults.discard("undervoltage")
        if "watchdog" in self.faults:
            return
        moving_cmd = bool(np.any(self.setpoint != 0.0))
        if t - self.last_feed > wd or (moving_cmd and t - self.cmd_t > wd):
            self.faults.add("watchdog")
            self.setpoint[:] = 0.0
            self.watchdog_trips += 1
            self.trip_times.append(t)
            self._watch_stop = bool(np.any(np.abs(self.omega) >= 0.05 * self.board.no_load_radps))

    def _step(self, dt: float) -> None:
        b = self.board
        if self._at_rest:
            return
        if not np.any(self.setpoint) and np.all(np.abs(self.omega) < 1e-4):
            self.omega[:] = 0.0
            self._integ[:] = 0.0
            self._prev_e[:] = 0.0
            self._at_rest = True
            return
        if self._drive_enabled():
            kp, ki, kd = (self.params[k] / 65536.0 for k in ("pid_kp", "pid_ki", "pid_kd"))
            e = self.setpoint - self.omega
            lim = 1.0 / ki if ki > 0 else 0.0
            self._integ = np.clip(self._integ + e * dt, -lim, lim)
            u = np.clip(kp * e + ki * self._integ + kd * (e - self._prev_e) / dt, -1.0, 1.0)
            self._prev_e = e
            if self._miswired:  # output k's duty reaches wheel motor_ports[k], maybe reversed
                drive = np.zeros(4)
                drive[list(b.motor_ports)] = np.where(b.motor_reversed, -u, u)
                u = drive
            domega = (b.no_load_radps * u - self.omega) / b.motor_tau_s
        else:
            self._integ[:] = 0.0
            domega = -self.omega / b.brake_tau_s
        self.omega = self.omega + domega * dt
        self.angle = self.angle + self.omega * dt

    def _emit_sample(self, t: float) -> None:
        s = self._sample = (self._sample + 1) & 0xFF
        counts = self._counts()
        speeds = np.clip(self.omega, -SPEED_LIMIT_RADPS, SPEED_LIMIT_RADPS)
        wire_counts = ((counts + (1 << 31)) % (1 << 32)) - (1 << 31)
        group = [(self._c[n], self.cat.encode(n, {"sample": s, "count": int(c), "speed_radps": float(v)}))
                 for n, c, v in zip(WHEEL_MESSAGES, wire_counts, speeds, strict=True)]
        mcu_us = int(round((t - self.t0) * 1e6)) & 0xFFFFFFFF
        group.append((self._c["WHEEL_TIME"], self.cat.encode("WHEEL_TIME", {"sample": s, "mcu_time_us": mcu_us})))
        self._outbox.append(group)
        self.samples.append((t, s, tuple(int(c) for c in counts), tuple(float(v) for v in speeds)))

    def _emit_status(self) -> None:
        f = self.faults
        if "estop" in f:
            mode = "estop"
        elif f & (LATCHED_FAULTS | {"undervoltage"}):
            mode = "fault"
        elif "watchdog" in f:
            mode = "watchdog"
        elif np.any(self.setpoint != 0.0):
            mode = "driving"
        else:
            mode = "idle"
        sig: dict[str, float] = {f"fault_{n}": int(n in f) for n in FAULTS}
        sig.update(mode=self.cat.mode_codes[mode],
                   battery_v=min(max(self.battery_v, 0.0), 65.535), last_cmd_seq=self.last_cmd_seq,
                   rx_errors=self.rx_errors & 0xFF, watchdog_trips=self.watchdog_trips & 0xFF)
        self._outbox.append([(self._c["STATUS"], self.cat.encode("STATUS", sig))])


@dataclasses.dataclass
class LinkFaults:
    """Fault injection on the emulator's link (change the attributes while it runs)."""

    drop_tx: float = 0.0  # fraction of frames to the host that are lost
    drop_rx: float = 0.0  # fraction of frames from the host that are lost
    flip_tx: float = 0.0  # fraction of bytes to the host with one bit flipped (serial)
    flip_rx: float = 0.0  # fraction of bytes from the host with one bit flipped (serial)
    silent: bool = False  # the MCU sends nothing
    deaf: bool = False  # the MCU hears nothing


class _EmulatorThread:
    """Start/stop/join and request handling shared by the front ends."""

    def __init__(self, firmware: McuFirmware | None, faults: LinkFaults | None, seed: int) -> None:
        self.firmware = firmware or McuFirmware()
        self.faults = faults or LinkFaults()
        self.rng = random.Random(seed)
        self.counters: collections.Counter[str] = collections.Counter()
        self._stop = threading.Event()
        self._requests: queue.Queue = queue.Queue()
        self._thread: threading.Thread | None = None
        self.error: str | None = None  # why the emulator thread died, if it did

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self):
        self._setup()
        self._thread = threading.Thread(target=self._run_safe, name=type(self).__name__, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self._teardown()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def cpu_seconds(self) -> float | None:
        return cpu_seconds(self._thread) if self._thread is not None else None

    def _request(self, fn, *args) -> None:
        """Run ``fn`` in the emulator thread and wait for it (bounded)."""
        if self._thread is None:
            fn(*args)
            return
        done = threading.Event()
        self._requests.put((fn, args, done))
        if not done.wait(timeout=5.0):
            raise TimeoutError("emulator thread did not answer")

    def _serve_requests(self) -> None:
        while True:
            try:
                fn, args, done = self._requests.get_nowait()
            except queue.Empty:
                return
            try:
                fn(*args)
            finally:
                done.set()

    def _run_safe(self) -> None:
        try:
            while not self._stop.is_set():
                self._serve_requests()
                self._tick()
        except Exception as e:  # never a silent half-dead emulator: the owner sees ``error``
            self.error = f"{type(e).__name__}: {e}"
            self._stop.set()

    def _reboot(self, board: BoardConfig | None = None) -> None:
        self.firmware = self.firmware.rebooted(board)

    def _deliver(self, code: int, payload: bytes, now: float) -> None:
        if self.faults.deaf or (self.faults.drop_rx and self.rng.random() < self.faults.drop_rx):
            self.counters["rx_dropped"] += 1
            return
        self.firmware.handle(code, payload, now)

    def _setup(self) -> None: ...
    def _teardown(self) -> None: ...
    def _tick(self) -> None: ...


class SerialEmulator(_EmulatorThread):
    """The MCU on a pseudo-terminal. ``path`` is a stable symlink to the pty (like a udev
    by-id link), so ``disconnect()`` / ``reconnect()`` behave like pulling and replugging USB."""

    def __init__(self, firmware: McuFirmware | None = None, *, baud: int = 115200,
                 faults: LinkFaults | None = None, seed: int = 0, link_dir: str | None = None) -> None:
        super().__init__(firmware, faults, seed)
        self.baud = int(baud)
        self._dir = tempfile.mkdtemp(prefix="mcu-emu-", dir=link_dir)
        self.path = os.path.join(self._dir, "ttyMCU0")
        self._master: int | None = None
        self._slave: int | None = None
        self._deframer = Deframer(catalog().lengths, on_error=self._rx_error)
        self._txbuf = bytearray()
        self._credit = 0.0
        self._last_tick = time.monotonic()
        self._tx_seq = 0
        self.connected = False

    def _rx_error(self, kind: str) -> None:
        self.counters[f"rx_{kind}"] += 1
        self.firmware.note_rx_error()

    # link control (any thread) ------------------------------------------------------------
    def disconnect(self) -> float:
        """Pull the plug: the pty goes away. Returns the time it happened (monotonic)."""
        box = []
        self._request(lambda: box.append(self._close_pty()))
        return box[0]

    def reconnect(self, reboot: bool = False, board: BoardConfig | None = None) -> None:
        """Plug back in (a new pty behind the same path); ``reboot`` also restarts the firmware
        (as ``board``, e.g. one claiming another protocol version, if given)."""
        def _do():
            if reboot:
                self._reboot(board)
            self._open_pty()
        self._request(_do)

    def _open_pty(self) -> None:
        self._close_pty()
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        tmp = self.path + ".new"
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.path)
        self._master, self._slave = master, slave
        self._deframer.resync()
        self._txbuf.clear()
        self._credit = 0.0
        self.connected = True

    def _close_pty(self) -> float:
        t = time.monotonic()
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None
        self.connected = False
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        return t

    def _setup(self) -> None:
        self._open_pty()
        self._last_tick = time.monotonic()

    def _teardown(self) -> None:
        self._close_pty()
        shutil.rmtree(self._dir, ignore_errors=True)

    # the loop ------------------------------------------------------------------------------
    def _tick(self) -> None:
        if self._master is None:
            self._stop.wait(0.002)
            self.firmware.advance(time.monotonic())
            self.firmware.take_output()  # nobody listens
            return
        try:
            r, _, _ = select.select([self._master], [], [], 0.002)
            data = os.read(self._master, 4096) if r else b""
        except OSError:  # no reader on the other side yet
            data = b""
        now = time.monotonic()
        if data:
            data = self._flip(data, self.faults.flip_rx, "rx_flipped_bytes")
            for frame in self._deframer.feed(data):
                self.counters["rx_frames"] += 1
                for code, payload in frame.messages:
                    self._deliver(code, payload, now)
        self.firmware.advance(now)
        fw_out = self.firmware.take_output()
        lengths = catalog().lengths
        for group in fw_out:
            if self.faults.silent or (self.faults.drop_tx and self.rng.random() < self.faults.drop_tx):
                self.counters["tx_dropped"] += 1
                continue
            wire = encode_frame(self._tx_seq, group, lengths)
            self._tx_seq = (self._tx_seq + 1) & 0xFF
            if len(self._txbuf) + len(wire) > 8192:
                self.counters["tx_overflows"] += 1  # the MCU's TX ring is full: frame lost
                continue
            self._txbuf += self._flip(wire, self.faults.flip_tx, "tx_flipped_bytes")
            self.counters["tx_frames"] += 1
        self._pace(now)

    def _pace(self, now: float) -> None:
        """Write no faster than the UART would: baud / 10 bytes per second."""
        elapsed, self._last_tick = now - self._last_tick, now
        if not self._txbuf:
            self._credit = 0.0
            return
        self._credit = min(self._credit + elapsed * self.baud / 10.0, max(16.0, self.baud / 10.0 * 0.05))
        n = min(len(self._txbuf), int(self._credit))
        if n <= 0 or self._master is None:
            return
        try:
            written = os.write(self._master, self._txbuf[:n])
        except (BlockingIOError, OSError):
            written = 0
        del self._txbuf[:written]
        self._credit -= written

    def _flip(self, data: bytes, rate: float, counter: str) -> bytes:
        if rate <= 0:
            return data
        out = bytearray(data)
        rnd, getbits = self.rng.random, self.rng.getrandbits
        for i in range(len(out)):
            if rnd() < rate:
                out[i] ^= 1 << getbits(3)
                self.counters[counter] += 1
        return bytes(out)


class CanEmulator(_EmulatorThread):
    """The MCU as a node on a python-can bus (``interface="virtual"`` is in-process)."""

    def __init__(self, firmware: McuFirmware | None = None, *, channel: str = "robotnav",
                 interface: str = "virtual", faults: LinkFaults | None = None, seed: int = 0,
                 bus_factory=None) -> None:
        super().__init__(firmware, faults, seed)
        self.channel, self.interface = channel, interface
        self._bus_factory = bus_factory
        self._bus: can.BusABC | None = None
        self.connected = False

    def _make_bus(self):
        import can

        if self._bus_factory is not None:
            return self._bus_factory()
        return can.Bus(interface=self.interface, channel=self.channel, receive_own_messages=False)

    def disconnect(self) -> float:
        """The MCU leaves the bus (bus-off, cable pulled). Returns the time (monotonic)."""
        box = []

        def _do():
            self.connected = False
            box.append(time.monotonic())
        self._request(_do)
        return box[0]

    def reconnect(self, reboot: bool = False, board: BoardConfig | None = None) -> None:
        def _do():
            if reboot:
                self._reboot(board)
            if self._bus is not None:
                while self._bus.recv(0) is not None:  # what arrived while off the bus is lost
                    pass
            self.connected = True
        self._request(_do)

    def _setup(self) -> None:
        self._bus = self._make_bus()
        self.connected = True

    def _teardown(self) -> None:
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def _tick(self) -> None:
        import can

        fw = self.firmware
        node = fw.board.node_id
        bus = self._bus
        if bus is None:  # not set up (yet)
            return
        msg = bus.recv(0.002)
        now = time.monotonic()
        cat = catalog()
        while msg is not None:
            if self.connected and not msg.is_error_frame and not msg.is_extended_id:
                code, dest = cat.split_can_id(msg.arbitration_id)
                if dest == node and cat.knows(code):
                    if len(msg.data) != cat.lengths[code]:
                        fw.note_rx_error()
                    else:
                        self._deliver(code, bytes(msg.data), now)
            msg = bus.recv(0)
        fw.advance(now)
        for group in fw.take_output():
            if not self.connected or self.faults.silent:
                continue
            for code, payload in group:
                if self.faults.drop_tx and self.rng.random() < self.faults.drop_tx:
                    self.counters["tx_dropped"] += 1
                    continue
                bus.send(can.Message(arbitration_id=cat.can_id(code, node), data=payload,
                                     is_extended_id=False))
                self.counters["tx_frames"] += 1


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)


def _check_args(args) -> str | None:
    """The first impossible argument, as one line; None if all are possible."""
    from firmware_proto.catalog import MAX_NODE_ID

    if args.baud <= 0:
        return f"--baud: expected a whole number > 0, got {args.baud}"
    if not 0 <= args.node <= MAX_NODE_ID:
        return f"--node: expected a CAN node id from 0 to {MAX_NODE_ID}, got {args.node}"
    if not 0.0 <= args.flip <= 1.0:
        return f"--flip: expected a fraction from 0 to 1, got {args.flip}"
    if args.protocol_version is not None and not 0 <= args.protocol_version <= 255:
        return f"--protocol-version: expected a whole number from 0 to 255 (one byte), got {args.protocol_version}"
    return None


WHEEL_SHORT = ("fl", "fr", "rl", "rr")


def _wiring(args) -> tuple[tuple[int, int, int, int], tuple[bool, bool, bool, bool]] | str:
    """``--swap`` / ``--reverse`` as BoardConfig's motor_ports and motor_reversed, or the problem."""
    ports = [0, 1, 2, 3]
    if args.swap:
        names = [n.strip().lower() for n in args.swap.split(",")]
        if len(names) != 2 or not all(n in WHEEL_SHORT for n in names) or names[0] == names[1]:
            return f"--swap: expected two different wheels of fl, fr, rl, rr (e.g. fl,rl), got {args.swap!r}"
        a, b = (WHEEL_SHORT.index(n) for n in names)
        ports[a], ports[b] = b, a
    rev = [False] * 4
    for w in args.reverse:
        if w.lower() not in WHEEL_SHORT:
            return f"--reverse: expected one of fl, fr, rl, rr, got {w!r}"
        rev[WHEEL_SHORT.index(w.lower())] = True
    return (ports[0], ports[1], ports[2], ports[3]), (rev[0], rev[1], rev[2], rev[3])


def main(argv: list[str] | None = None) -> int:
    """Serve until a stop signal (SIGINT, SIGTERM, SIGHUP, SIGQUIT): each one removes the pty's
    symlink and its directory before exiting 0. Bad arguments: one line, exit 2. The emulator
    thread dying: one line, exit 1."""
    stop = threading.Event()
    got: list[str] = []

    def on_signal(signum, _frame):
        got.append(signal.Signals(signum).name)
        stop.set()

    for s in STOP_SIGNALS:  # first of all: a signal at any moment from here still cleans up
        signal.signal(s, on_signal)
    p = argparse.ArgumentParser(prog="python -m drivers.motors.emulator",
                                description="emulate the motor MCU on a pty (or a CAN bus) until Ctrl-C")
    p.add_argument("--baud", type=int, default=115200, help="paced like a UART at this rate")
    p.add_argument("--can", metavar="CHANNEL", help="be a CAN node on this channel instead (e.g. vcan0)")
    p.add_argument("--interface", default="socketcan", help="python-can interface for --can")
    p.add_argument("--node", type=int, default=0, help="CAN node id (0..15)")
    p.add_argument("--flip", type=float, default=0.0, help="fraction of bytes to flip (serial)")
    p.add_argument("--protocol-version", type=int, default=None, help="claim another protocol version")
    p.add_argument("--swap", metavar="A,B", help="wiring fault: the motors of two wheels swapped (fl, fr, rl, rr), e.g. fl,rl")
    p.add_argument("--reverse", metavar="W", action="append", default=[],
                   help="wiring fault: this wheel's motor leads reversed (fl, fr, rl, rr; repeatable)")
    args = p.parse_args(argv)
    problem = _check_args(args)
    if problem:
        print(f"{p.prog}: {problem}", file=sys.stderr)
        return 2
    wiring = _wiring(args)
    if isinstance(wiring, str):
        print(f"{p.prog}: {wiring}", file=sys.stderr)
        return 2
    fw = McuFirmware(BoardConfig(node_id=args.node, protocol_version=args.protocol_version,
                                 motor_ports=wiring[0], motor_reversed=wiring[1]))
    faults = LinkFaults(flip_tx=args.flip, flip_rx=args.flip)
    emu: _EmulatorThread
    if args.can:
        emu = CanEmulator(fw, channel=args.can, interface=args.interface, faults=faults)
        where = f"CAN {args.interface}:{args.can} node {args.node}"
    else:
        emu = SerialEmulator(fw, baud=args.baud, faults=faults)
        where = None
    status = 0
    try:
        emu.start()
        print(getattr(emu, "path", "") if where is None else where, flush=True)
        while not stop.wait(0.2):
            if not emu.alive:
                print(f"{p.prog}: the emulator stopped: {emu.error or 'thread ended'}", file=sys.stderr)
                status = 1
                break
    except Exception as e:  # e.g. no such CAN interface
        print(f"{p.prog}: {type(e).__name__}: {e}", file=sys.stderr)
        status = 1
    finally:
        emu.stop()  # removes the symlink and its directory
    if got:
        print(f"{p.prog}: {got[0]}: stopped", file=sys.stderr)
    return status


if __name__ == "__main__":
    raise SystemExit(main())
