"""A byte-level RPLidar emulator on a real pseudo-terminal.

It speaks the RPLidar serial protocol (A1/A2/A3 family, protocol v1): GET_INFO, GET_HEALTH,
GET_SAMPLERATE, SCAN / FORCE_SCAN (5-byte measurement packets), EXPRESS_SCAN (84-byte capsules),
STOP, RESET and SET_PWM, with the exact 7-byte response descriptors. Output is paced like the real
sensor: bytes leave no faster than the baud rate allows (115200 8N1 ≈ 11.5 kB/s) and samples are
produced at a fixed sample rate (2000/s standard, 4000/s express) while the head turns at
``rotation_hz`` (5.5–10 Hz).

Ranges come from a callable ``ranges(directions_rad) -> ranges_m`` where the directions are CCW
radians in the sensor's own upright frame (device angle θ clockwise ⇒ direction −θ); NaN means
"no return" (sent as distance 0, quality 0). The default is :class:`Room`, a fixed rectangular room
with a pillar and an open doorway. A simulated world that moves passes ``ranges_at(directions_rad,
times_s) -> ranges_m`` instead: each sample with the clock time it is measured at (hardware in
the loop, :mod:`robotnav.hil`).

Faults, injectable while serving: :meth:`inject_garbage` (stray bytes), :meth:`go_silent` (the
device stops talking and ignores commands), :meth:`set_health` (warning / protection-stop error with
an error code), :meth:`drop_bytes` (bytes lost on the wire), :meth:`corrupt_next_descriptor`,
:meth:`hold` (output held back, then delivered at once: a host that fell behind).

Run ``python -m drivers.lidar.emulator``: it prints the pty path and serves until interrupted.
"""

from __future__ import annotations

import argparse
import collections
import fcntl
import math
import os
import select
import signal
import struct
import sys
import threading
import tty
from typing import Callable

import numpy as np

from robotnav.core.clock import Clock, MonotonicClock

SYNC = 0xA5
SYNC2 = 0x5A

CMD_STOP = 0x25
CMD_RESET = 0x40
CMD_SCAN = 0x20
CMD_FORCE_SCAN = 0x21
CMD_EXPRESS_SCAN = 0x82
CMD_GET_INFO = 0x50
CMD_GET_HEALTH = 0x52
CMD_GET_SAMPLERATE = 0x59
CMD_SET_PWM = 0xF0

SEND_MODE_SINGLE = 0x0
SEND_MODE_MULTI = 0x1

HEALTH_GOOD, HEALTH_WARNING, HEALTH_ERROR = 0, 1, 2

EXPRESS_PACKET_LEN = 84
EXPRESS_SAMPLES = 32
STANDARD_PACKET_LEN = 5


def descriptor(size: int, send_mode: int, data_type: int) -> bytes:
    """The 7-byte response descriptor: A5 5A, 30-bit length + 2-bit send mode (LE), data type."""
    return bytes([SYNC, SYNC2]) + struct.pack("<I", (size & 0x3FFFFFFF) | (send_mode << 30)) + bytes([data_type])


DESC_INFO = descriptor(20, SEND_MODE_SINGLE, 0x04)
DESC_HEALTH = descriptor(3, SEND_MODE_SINGLE, 0x06)
DESC_SAMPLERATE = descriptor(4, SEND_MODE_SINGLE, 0x15)
DESC_SCAN = descriptor(5, SEND_MODE_MULTI, 0x81)
DESC_EXPRESS = descriptor(84, SEND_MODE_MULTI, 0x82)


class Room:
    """A fixed rectangular room (origin at its lower-left corner) seen from ``sensor_xy``.

    A round pillar stands in it and one wall has an open doorway (no return). ``sensor_yaw_rad`` is
    the direction of the sensor's 0° heading in the room.
    """

    def __init__(self, width_m: float = 5.0, depth_m: float = 4.0, sensor_xy=(2.0, 1.5),
                 sensor_yaw_rad: float = 0.0, pillar=(3.5, 2.8, 0.3),
                 doorway_x_m: tuple[float, float] | None = (0.6, 1.4)) -> None:
        self.width_m, self.depth_m = float(width_m), float(depth_m)
        self.sensor_xy = np.asarray(sensor_xy, dtype=float)
        self.sensor_yaw_rad = float(sensor_yaw_rad)
        self.pillar = pillar
        self.doorway_x_m = doorway_x_m

    def __call__(self, directions_rad: np.ndarray) -> np.ndarray:
        a = np.asarray(directions_rad, dtype=float) + self.sensor_yaw_rad
        dx, dy = np.cos(a), np.sin(a)
        px, py = self.sensor_xy
        with np.errstate(divide="ignore", invalid="ignore"):
            tx = np.where(dx > 1e-12, (self.width_m - px) / dx, np.where(dx < -1e-12, -px / dx, np.inf))
            ty = np.where(dy > 1e-12, (self.depth_m - py) / dy, np.where(dy < -1e-12, -py / dy, np.inf))
        r = np.minimum(tx, ty)
        if self.doorway_x_m is not None:  # a doorway in the bottom wall (y = 0): nothing comes back
            hit_x = px + ty * dx
            door = (ty <= tx) & (dy < 0) & (hit_x >= self.doorway_x_m[0]) & (hit_x <= self.doorway_x_m[1])
            r = np.where(door, np.nan, r)
        if self.pillar is not None:
            cx, cy, rad = self.pillar
            ox, oy = cx - px, cy - py
            b = dx * ox + dy * oy
            disc = b * b - (ox * ox + oy * oy - rad * rad)
            with np.errstate(invalid="ignore"):
                t = b - np.sqrt(disc)
            hit = (disc >= 0) & (t > 0)
            r = np.where(hit & ~(t > r), t, r)  # a pillar hit in front of the wall (or the doorway)
        return r


def encode_standard(angles_deg: np.ndarray, dist_mm: np.ndarray, quality: np.ndarray,
                    new_scan: np.ndarray) -> bytes:
    """5-byte measurement packets, vectorised."""
    n = len(angles_deg)
    out = np.empty((n, 5), dtype=np.uint8)
    s = new_scan.astype(np.uint8)
    out[:, 0] = (quality.astype(np.uint8) << 2) | ((1 - s) << 1) | s
    aq6 = (np.mod(angles_deg, 360.0) * 64.0).astype(np.uint32) & 0x7FFF
    out[:, 1] = ((aq6 & 0x7F) << 1) | 1
    out[:, 2] = aq6 >> 7
    dq2 = np.clip(np.round(dist_mm * 4.0), 0, 0xFFFF).astype(np.uint32)
    out[:, 3] = dq2 & 0xFF
    out[:, 4] = dq2 >> 8
    return out.tobytes()


def encode_express(start_deg: float, start_flag: bool, dist_mm: np.ndarray, dtheta_deg: np.ndarray) -> bytes:
    """One 84-byte express capsule: 16 cabins of two (distance, angle compensation) samples."""
    d = np.clip(np.round(dist_mm), 0, 0x3FFF).astype(np.uint32)
    q3 = np.round(dtheta_deg * 8.0).astype(np.int64)
    sign = (q3 < 0).astype(np.uint32)
    mag = np.minimum(np.abs(q3), 31).astype(np.uint32)
    d1, d2, s1, s2, m1, m2 = d[0::2], d[1::2], sign[0::2], sign[1::2], mag[0::2], mag[1::2]
    cab = np.empty((16, 5), dtype=np.uint8)
    cab[:, 0] = ((d1 & 0x3F) << 2) | (s1 << 1) | ((m1 >> 4) & 1)
    cab[:, 1] = d1 >> 6
    cab[:, 2] = ((d2 & 0x3F) << 2) | (s2 << 1) | ((m2 >> 4) & 1)
    cab[:, 3] = d2 >> 6
    cab[:, 4] = (m1 & 0xF) | ((m2 & 0xF) << 4)
    sq6 = int(math.fmod(start_deg, 360.0) * 64.0) & 0x7FFF
    body = bytes([sq6 & 0xFF, ((sq6 >> 8) & 0x7F) | (0x80 if start_flag else 0)]) + cab.tobytes()
    cs = 0
    for b in body:
        cs ^= b
    return bytes([0xA0 | (cs & 0x0F), 0x50 | (cs >> 4)]) + body


class RPLidarEmulator:
    """An RPLidar on a pseudo-terminal, served by one thread. ``path`` is the port to open."""

    def __init__(self, *, model: int = 0x18, firmware: tuple[int, int] = (1, 29), hardware: int = 7,
                 serial_number: bytes = bytes.fromhex("0123456789ABCDEF0123456789ABCDEF"),
                 rotation_hz: float = 10.0, standard_sps: float = 2000.0, express_sps: float = 4000.0,
                 baudrate: int = 115200, ranges: Callable[[np.ndarray], np.ndarray] | None = None,
                 ranges_at: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
                 reset_time_s: float = 0.3, scanning_at_start: bool = False, seed: int = 0,
                 tick_s: float = 0.002, clock: Clock | None = None) -> None:
        if not rotation_hz > 0 or not standard_sps > 0 or not express_sps > 0:
            raise ValueError("rotation_hz and the sample rates must be > 0")
        capacity = baudrate / 10.0  # bytes/s on an 8N1 line
        if standard_sps * STANDARD_PACKET_LEN > capacity or express_sps / EXPRESS_SAMPLES * EXPRESS_PACKET_LEN > capacity:
            raise ValueError(f"{baudrate} baud cannot carry {standard_sps:g} standard / {express_sps:g} "
                             f"express samples per second")
        if len(serial_number) != 16:
            raise ValueError("serial_number must be 16 bytes")
        self.model, self.firmware, self.hardware, self.serial_number = model, firmware, hardware, serial_number
        self.rotation_hz, self.standard_sps, self.express_sps = rotation_hz, standard_sps, express_sps
        self.baudrate = baudrate
        self.ranges = ranges or Room()
        self.ranges_at = ranges_at
        self.reset_time_s = reset_time_s
        self.tick_s = tick_s
        self.clock = clock or MonotonicClock()
        self._rng = np.random.default_rng(seed)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # device state (guarded by _lock)
        self._mode: str | None = None  # None (idle), "standard", "express"
        self._scan_t0 = 0.0
        self._sample_k = 0  # next sample index of the running scan
        self._express_first = True
        self._angle0_deg = 0.0
        self._health = (HEALTH_GOOD, 0)
        self._health_sticky = False
        self._resetting_until: float | None = None
        self._silent_until: float | None = None
        self._hold_until: float | None = None
        self._drop = 0
        self._corrupt_descriptor = False
        self.pwm = 0
        self.commands: collections.Counter[str] = collections.Counter()
        self.stats: collections.Counter[str] = collections.Counter()
        self._rx = bytearray()
        self._out = bytearray()
        self._tx_t = 0.0
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        fl = fcntl.fcntl(self._master, fcntl.F_GETFL)
        fcntl.fcntl(self._master, fcntl.F_SETFL, fl | os.O_NONBLOCK)
        self.path = os.ttyname(self._slave)
        if scanning_at_start:  # a previous process died without STOP: the device is still scanning
            self._start_scan("standard", self.clock.now(), send_descriptor=False)

    # lifecycle -------------------------------------------------------------------------------
    def start(self) -> RPLidarEmulator:
        if self._thread is None:
            self._tx_t = self.clock.now()
            self._thread = threading.Thread(target=self._serve, name="rplidar-emulator", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        """Stop serving, join the thread and close the pty."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self._master = self._slave = -1

    def __enter__(self) -> RPLidarEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # state seen by tests ---------------------------------------------------------------------
    @property
    def scanning(self) -> str | None:
        with self._lock:
            return self._mode

    @property
    def pwm_motor(self) -> bool:
        """True if the motor is controlled by PWM (A2/A3) rather than by DTR (A1)."""
        return (self.model >> 4) >= 2

    def samples_per_revolution(self, mode: str = "standard") -> float:
        return (self.standard_sps if mode == "standard" else self.express_sps) / self.rotation_hz

    # fault injection -------------------------------------------------------------------------
    def inject_garbage(self, data: bytes | int) -> None:
        """Stray bytes on the line, between two packets (an int: that many random bytes)."""
        if isinstance(data, int):
            data = self._rng.integers(0, 256, size=data, dtype=np.uint8).tobytes()
        with self._lock:
            self._out.extend(data)
            self.stats["garbage_bytes"] += len(data)

    def go_silent(self, seconds: float | None) -> None:
        """The device stops transmitting and ignores commands for ``seconds`` (None: until resumed)."""
        with self._lock:
            self._silent_until = math.inf if seconds is None else self.clock.now() + seconds

    def resume(self) -> None:
        with self._lock:
            self._silent_until = None

    def set_health(self, status: int, error_code: int = 0, sticky: bool = False) -> None:
        """Report ``status`` (0 good, 1 warning, 2 error = protection stop) with ``error_code``.

        An error stops a running scan and refuses new ones; RESET clears it unless ``sticky``.
        """
        with self._lock:
            self._health = (int(status), int(error_code) & 0xFFFF)
            self._health_sticky = sticky
            if status == HEALTH_ERROR:
                self._mode = None

    def drop_bytes(self, n: int) -> None:
        """Lose the next ``n`` bytes the device sends."""
        with self._lock:
            self._drop += int(n)

    def corrupt_next_descriptor(self) -> None:
        """The next response descriptor has a wrong first sync byte."""
        with self._lock:
            self._corrupt_descriptor = True

    def hold(self, seconds: float) -> None:
        """Keep producing data but deliver none for ``seconds``, then all of it at once."""
        with self._lock:
            self._hold_until = self.clock.now() + seconds

    # the serving thread ----------------------------------------------------------------------
    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master], [], [], self.tick_s)
            except (OSError, ValueError):
                return
            if ready:
                try:
                    data = os.read(self._master, 4096)
                except BlockingIOError:
                    data = b""
                except OSError:
                    return
                if data:
                    with self._lock:
                        self._rx.extend(data)
            now = self.clock.now()
            with self._lock:
                self._step(now)
                self._transmit(now)

    def _silent(self, now: float) -> bool:
        if self._silent_until is not None and now >= self._silent_until:
            self._silent_until = None
        return self._silent_until is not None

    def _step(self, now: float) -> None:
        if self._resetting_until is not None:
            if now < self._resetting_until:
                self._rx.clear()
                return
            self._resetting_until = None
            if not self._health_sticky:
                self._health = (HEALTH_GOOD, 0)
            major, minor = self.firmware
            banner = (f"RP LIDAR System.\r\nFirmware Ver {major}.{minor:02d} - rtm, "
                      f"HW Ver {self.hardware}\r\nModel: {self.model:X}\r\n")
            self._out.extend(banner.encode("ascii"))
        if self._silent(now):
            self._rx.clear()  # a hung device hears nothing
            self._generate(now, discard=True)
            return
        self._handle_commands(now)
        self._generate(now)

    def _handle_commands(self, now: float) -> None:
        rx = self._rx
        while rx:
            i = rx.find(bytes([SYNC]))
            if i < 0:
                self.stats["rx_junk_bytes"] += len(rx)
                rx.clear()
                return
            if i:
                self.stats["rx_junk_bytes"] += i
                del rx[:i]
            if len(rx) < 2:
                return
            cmd = rx[1]
            if cmd & 0x80:  # a request with a payload: size, payload, checksum
                if len(rx) < 3 or len(rx) < 4 + rx[2]:
                    return
                size = rx[2]
                frame = bytes(rx[:4 + size])
                del rx[:4 + size]
                cs = 0
                for b in frame[:-1]:
                    cs ^= b
                if cs != frame[-1]:
                    self.stats["rx_bad_checksum"] += 1
                    continue
                self._command(cmd, frame[3:3 + size], now)
            else:
                del rx[:2]
                self._command(cmd, b"", now)
                if self._resetting_until is not None:
                    rx.clear()
                    return

    def _command(self, cmd: int, payload: bytes, now: float) -> None:
        if cmd == CMD_STOP:
            self.commands["stop"] += 1
            self._mode = None
        elif cmd == CMD_RESET:
            self.commands["reset"] += 1
            self._mode = None
            self._out.clear()
            self._resetting_until = now + self.reset_time_s
        elif cmd == CMD_GET_INFO:
            self.commands["get_info"] += 1
            if self._mode is None:  # ignored while scanning, as the device does
                major, minor = self.firmware
                self._send_response(DESC_INFO, bytes([self.model, minor, major, self.hardware]) + self.serial_number)
        elif cmd == CMD_GET_HEALTH:
            self.commands["get_health"] += 1
            if self._mode is None:
                status, code = self._health
                self._send_response(DESC_HEALTH, bytes([status]) + struct.pack("<H", code))
        elif cmd == CMD_GET_SAMPLERATE:
            self.commands["get_samplerate"] += 1
            if self._mode is None:
                self._send_response(DESC_SAMPLERATE, struct.pack(
                    "<HH", round(1e6 / self.standard_sps), round(1e6 / self.express_sps)))
        elif cmd in (CMD_SCAN, CMD_FORCE_SCAN):
            self.commands["scan"] += 1
            if self._health[0] != HEALTH_ERROR:
                self._start_scan("standard", now)
        elif cmd == CMD_EXPRESS_SCAN:
            self.commands["express_scan"] += 1
            if self._health[0] != HEALTH_ERROR:
                self._start_scan("express", now)
        elif cmd == CMD_SET_PWM:
            self.commands["set_pwm"] += 1
            if len(payload) == 2:
                self.pwm = struct.unpack("<H", payload)[0]
        else:
            self.stats["rx_unknown_commands"] += 1

    def _send_response(self, desc: bytes, payload: bytes) -> None:
        if self._corrupt_descriptor:
            self._corrupt_descriptor = False
            desc = b"\x00" + desc[1:]
        self._out.extend(desc + payload)

    def _start_scan(self, mode: str, now: float, send_descriptor: bool = True) -> None:
        if send_descriptor:
            self._send_response(DESC_SCAN if mode == "standard" else DESC_EXPRESS, b"")
        self._angle0_deg = float(self._rng.uniform(0.0, 360.0))  # the head is wherever it is
        self._mode = mode
        self._scan_t0 = now
        self._sample_k = 0
        self._express_first = True

    def _motor_spinning(self) -> bool:
        return not self.pwm_motor or self.pwm > 0

    def _generate(self, now: float, discard: bool = False) -> None:
        """Append the packets whose samples are due by ``now``."""
        if self._mode is None:
            return
        sps = self.standard_sps if self._mode == "standard" else self.express_sps
        due = int((now - self._scan_t0) * sps)  # samples measured so far
        if self._mode == "express":
            due -= due % EXPRESS_SAMPLES
        if due <= self._sample_k:
            return
        k = np.arange(self._sample_k, due)
        self._sample_k = due
        if discard or not self._motor_spinning():
            return
        step = 360.0 * self.rotation_hz / sps  # degrees per sample, clockwise
        base = self._angle0_deg + step * k
        if self._mode == "standard":
            ang = np.mod(base, 360.0)
            prev = np.mod(base - step, 360.0)
            new_scan = ang < prev  # crossed 0°
            dist_mm, quality = self._measure(ang, self._scan_t0 + k / sps)
            self._out.extend(encode_standard(ang, dist_mm, quality, new_scan))
        else:
            for j in range(0, len(k), EXPRESS_SAMPLES):
                kb = base[j:j + EXPRESS_SAMPLES]
                dtheta = np.round(self._rng.uniform(-2.0, 2.0, size=EXPRESS_SAMPLES) * 8.0) / 8.0  # q3
                true = np.mod(kb - dtheta, 360.0)  # where each beam actually pointed
                dist_mm, _ = self._measure(true, self._scan_t0 + k[j:j + EXPRESS_SAMPLES] / sps)
                self._out.extend(encode_express(float(np.mod(kb[0], 360.0)), self._express_first, dist_mm, dtheta))
                self._express_first = False

    def _measure(self, device_deg: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance (mm, 0 = no return) and quality of samples measured at ``times``."""
        directions = -np.deg2rad(device_deg)
        if self.ranges_at is not None:
            r_m = np.asarray(self.ranges_at(directions, times), dtype=float)
        else:
            r_m = np.asarray(self.ranges(directions), dtype=float)
        ok = np.isfinite(r_m) & (r_m > 0.15) & (r_m < 12.0)
        dist_mm = np.where(ok, np.nan_to_num(r_m) * 1000.0, 0.0)
        quality = np.where(ok, 47, 0)
        return dist_mm, quality

    def _transmit(self, now: float) -> None:
        if not self._out:
            self._tx_t = now
            return
        if self._hold_until is not None:
            if now < self._hold_until:
                return
            self._hold_until = None
            n = len(self._out)  # the backlog arrives at once
        else:
            n = min(len(self._out), int((now - self._tx_t) * self.baudrate / 10.0))
            if n <= 0:
                return
        chunk = bytes(self._out[:n])
        del self._out[:n]
        self._tx_t = now if not self._out else self._tx_t + n * 10.0 / self.baudrate
        if self._drop:
            k = min(self._drop, len(chunk))
            self._drop -= k
            self.stats["dropped_bytes"] += k
            chunk = chunk[k:]
        if not chunk:
            return
        try:
            written = os.write(self._master, chunk)
        except BlockingIOError:
            written = 0
        except OSError:
            return
        self.stats["tx_bytes"] += written
        if written < len(chunk):  # the host is not reading: like a UART, the rest is lost
            self.stats["overrun_bytes"] += len(chunk) - written


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)


def _int0(text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number (0x.. for hex), got {text!r}") from None


def main(argv: list[str] | None = None) -> int:
    """Serve until a stop signal (SIGINT, SIGTERM, SIGHUP or SIGQUIT: the pty is closed, exit 0).
    Bad arguments: one line, exit 2. The serving thread dying: one line, exit 1."""
    done = threading.Event()
    for sig in STOP_SIGNALS:  # first of all: a signal at any moment from here still cleans up
        signal.signal(sig, lambda *_: done.set())
    p = argparse.ArgumentParser(prog="python -m drivers.lidar.emulator",
                                description="Serve an emulated RPLidar on a pseudo-terminal.")
    p.add_argument("--model", type=_int0, default=0x18, help="model byte (0x18 A1, 0x28 A2)")
    p.add_argument("--rotation-hz", type=float, default=10.0)
    p.add_argument("--standard-sps", type=float, default=2000.0, help="samples/s in SCAN mode")
    p.add_argument("--express-sps", type=float, default=4000.0, help="samples/s in EXPRESS_SCAN mode")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    problem = None
    if not 0 <= args.model <= 0xFF:
        problem = f"--model: expected one byte (0 to 0xFF), got {args.model}"
    elif not 1.0 <= args.rotation_hz <= 20.0:
        problem = f"--rotation-hz: expected a number from 1 to 20, got {args.rotation_hz}"
    elif args.seed < 0:
        problem = f"--seed: expected a whole number >= 0, got {args.seed}"
    if problem:
        print(f"{p.prog}: {problem}", file=sys.stderr)
        return 2
    try:
        emu = RPLidarEmulator(model=args.model, rotation_hz=args.rotation_hz,
                              standard_sps=args.standard_sps, express_sps=args.express_sps, seed=args.seed)
    except ValueError as e:
        print(f"{p.prog}: {e}", file=sys.stderr)
        return 2
    status = 0
    with emu:
        print(emu.path, flush=True)
        while not done.wait(0.2):
            if emu._thread is None or not emu._thread.is_alive():
                print(f"{p.prog}: the emulator stopped serving", file=sys.stderr)
                status = 1
                break
    return status


if __name__ == "__main__":
    sys.exit(main())
