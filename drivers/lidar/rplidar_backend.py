"""The ``rplidar`` backend: RPLidar A1/A2/A3 on rplidar-roboticia, hardened.

The library (module ``rplidar``) does the command side well enough: opening the port, sending
requests, checking response descriptors, starting and stopping scans. Its measurement loop and a
few replies are defective; :class:`HardenedRPLidar` subclasses it and fixes each defect:

* ``_read_response`` spins on ``inWaiting()`` with a 1 ms sleep forever when the device goes
  silent, ignoring its timeout → a blocking read that honours the timeout and raises;
* ``get_info()`` / ``get_health()`` *return a string* when bytes are pending → pending bytes are
  stopped and flushed first, and a reply that still cannot be had raises;
* the health error code is decoded byte-swapped → little-endian u16;
* ``start_motor()`` / ``stop_motor()`` call ``setDTR`` and ``SET_PWM`` whatever the model, and
  ``setDTR`` raises ``OSError(25)`` on a pseudo-terminal → DTR on the A1, PWM on the A2/A3, and
  only ENOTTY/EINVAL ("this port has no modem lines") is tolerated, counted and logged once;
* ``reset()`` sleeps a fixed 2 s → ``reset_wait_s``.

The measurement stream is not read through the library's per-sample generator (which dies on the
first bad packet, ``New scan flags mismatch``, and restarts the scan on input-buffer overflow
without telling anyone). A reader thread in :class:`RPLidarBackend` reads whole chunks, decodes
them with numpy (:class:`StandardDecoder`, :class:`ExpressDecoder`), assembles revolutions and, on
a bad packet, an overflowing input buffer or a silent device, stops, flushes and restarts the scan
and counts the event. A descriptor that is wrong or short at open (an unclean shutdown left the
device scanning) is recovered with stop, disconnect and reconnect.
"""

from __future__ import annotations

import dataclasses
import errno
import logging
import math
import threading
import time
from typing import Any, Callable, Literal, NamedTuple

import numpy as np
import serial
from rplidar import GET_HEALTH_BYTE, HEALTH_LEN, HEALTH_TYPE, RESET_BYTE, RPLidar, RPLidarException

from drivers.base import DriverDeps, Lidar
from drivers.devlock import DeviceBusy, open_serial
from robotnav.core.configschema import Invalid, param
from robotnav.core.errors import DeviceError
from robotnav.core.types import DeviceInfo, LaserScan, Pose2D, wrap_angle

log = logging.getLogger(__name__)

HEALTH_STATUSES = {0: "Good", 1: "Warning", 2: "Error"}
MODEL_NAMES = {1: "A1", 2: "A2", 3: "A3"}
STANDARD_LEN = 5
EXPRESS_LEN = 84
EXPRESS_SAMPLES = 32


def model_name(model: int) -> str:
    return f"RPLidar {MODEL_NAMES.get(model >> 4, 'unknown model')} (model 0x{model:02X})"


# -------------------------------------------------------------------------------------------------
# the library, with its defects fixed
# -------------------------------------------------------------------------------------------------
class HardenedRPLidar(RPLidar):
    """``rplidar.RPLidar`` with real timeouts, raising replies, a correct health code and
    model-aware motor control. ``count(name)`` is told about every tolerated event."""

    def __init__(self, port: str, baudrate: int = 115200, timeout: float = 0.5, *,
                 motor_control: str = "auto", motor_pwm: int = 660, reset_wait_s: float = 2.0,
                 count: Callable[[str], None] | None = None, logger: logging.Logger | None = None) -> None:
        self._count = count or (lambda name: None)
        self.motor_control = motor_control
        self.reset_wait_s = float(reset_wait_s)
        self.model: int | None = None
        self._dtr_noted = False
        self._serial: Any = None  # the library's port (a serial.Serial once connected)
        super().__init__(port, baudrate, timeout, logger)
        self._motor_speed = int(motor_pwm)

    def connect(self) -> None:
        """The library's connect, with the port locked for this process: a second opener (another
        robotnav, a probe) gets DeviceBusy naming the holder instead of a share of the bytes."""
        if self._serial is not None:
            self.disconnect()
        try:
            self._serial = open_serial("lidar", self.port, baudrate=self.baudrate, parity=serial.PARITY_NONE,
                                       stopbits=serial.STOPBITS_ONE, timeout=self.timeout)
        except serial.SerialException as err:
            raise RPLidarException(f"Failed to connect to the sensor due to: {err}") from None

    # replies -----------------------------------------------------------------------------
    def _read_response(self, dsize: int) -> bytes:
        """Read ``dsize`` bytes, blocking at most the port timeout (the library spins forever)."""
        data = self._serial.read(dsize)
        if len(data) != dsize:
            raise RPLidarException(f"Timeout: {len(data)} of {dsize} response bytes in {self.timeout:g} s")
        return data

    def drain_pending(self) -> None:
        """Stop whatever the device is sending and flush the input (the library returns a string)."""
        if self._serial.in_waiting:
            self._count("pending_flushed")
            self.logger.debug("bytes pending before a request: stopping and flushing")
            self.stop()

    def get_info(self) -> dict:
        self.drain_pending()
        info = super().get_info()
        if isinstance(info, str):  # bytes arrived between the flush and the library's check
            raise RPLidarException(info)
        self.model = info["model"]
        return info

    def get_health(self) -> tuple[str, int]:
        """(status, error_code) with the code decoded as the little-endian u16 it is."""
        self.drain_pending()
        self._send_cmd(GET_HEALTH_BYTE)
        dsize, is_single, dtype = self._read_descriptor()
        if dsize != HEALTH_LEN or not is_single or dtype != HEALTH_TYPE:
            raise RPLidarException(f"Wrong get_health descriptor (size {dsize}, single {is_single}, type {dtype})")
        raw = self._read_response(dsize)
        status = HEALTH_STATUSES.get(raw[0])
        if status is None:
            raise RPLidarException(f"Unknown health status {raw[0]}")
        return status, raw[1] | (raw[2] << 8)

    def reset(self) -> None:
        self.logger.info("Resetting the sensor")
        self._send_cmd(RESET_BYTE)
        time.sleep(self.reset_wait_s)
        self.clean_input()

    # motor -------------------------------------------------------------------------------
    @property
    def motor_uses_pwm(self) -> bool:
        if self.motor_control != "auto":
            return self.motor_control == "pwm"
        return self.model is not None and (self.model >> 4) >= 2

    def start_motor(self) -> None:
        if self.motor_uses_pwm:
            self._set_pwm(self._motor_speed)
        else:
            self._set_dtr(False)  # the A1's adapter runs the motor with DTR low
        self.motor_running = True

    def stop_motor(self) -> None:
        if self.motor_uses_pwm:
            self._set_pwm(0)
        else:
            self._set_dtr(True)
        self.motor_running = False

    def _set_dtr(self, level: bool) -> None:
        try:
            self._serial.dtr = level
        except OSError as e:
            # A pseudo-terminal (or an adapter without modem lines) has no DTR: ENOTTY/EINVAL.
            # Anything else (EIO: the adapter went away) is a real failure and propagates.
            if e.errno not in (errno.ENOTTY, errno.EINVAL):
                raise
            self._count("dtr_unsupported")
            if not self._dtr_noted:
                self._dtr_noted = True
                log.debug("lidar: %s has no DTR line (%s); motor control by DTR skipped", self.port, e)


# -------------------------------------------------------------------------------------------------
# the measurement stream, decoded with numpy
# -------------------------------------------------------------------------------------------------
class Measures(NamedTuple):
    angle_deg: np.ndarray  # clockwise device degrees, [0, 360)
    dist_mm: np.ndarray
    valid: np.ndarray  # bool
    new_rev: np.ndarray  # bool: first sample of a revolution

    def __len__(self) -> int:
        return int(self.angle_deg.shape[0])

    def part(self, a: int, b: int | None = None) -> Measures:
        return Measures(*(x[a:b] for x in self))


EMPTY = Measures(np.zeros(0), np.zeros(0), np.zeros(0, bool), np.zeros(0, bool))


class StandardDecoder:
    """SCAN mode: 5-byte packets (quality, S, !S, check bit, angle q6, distance q2)."""

    packet_len = STANDARD_LEN
    latency_samples = 0

    def __init__(self) -> None:
        self._buf = bytearray()

    def reset(self) -> None:
        self._buf.clear()

    def feed(self, data: bytes) -> tuple[Measures, bool]:
        """Decode what is complete; ``bad`` is True if a packet failed its checks (the rest of the
        chunk is then dropped: the stream is out of step)."""
        self._buf.extend(data)
        n = len(self._buf) // STANDARD_LEN
        arr = np.frombuffer(bytes(self._buf[:n * STANDARD_LEN]), dtype=np.uint8).reshape(n, STANDARD_LEN)
        del self._buf[:n * STANDARD_LEN]
        b0 = arr[:, 0]
        s = b0 & 1
        bad_rows = (s == ((b0 >> 1) & 1)) | ((arr[:, 1] & 1) != 1)
        bad = bool(bad_rows.any())
        if bad:
            arr = arr[:int(np.argmax(bad_rows))]
            s = s[:len(arr)]
            self._buf.clear()
        a = arr.astype(np.uint32)
        angle = ((a[:, 1] >> 1) | (a[:, 2] << 7)) / 64.0
        dist = (a[:, 3] | (a[:, 4] << 8)) / 4.0
        valid = ((a[:, 0] >> 2) > 0) & (dist > 0)
        return Measures(angle, dist, valid, s.astype(bool)), bad


class ExpressDecoder:
    """EXPRESS_SCAN mode: 84-byte capsules of 32 samples. A capsule's angles need the next
    capsule's start angle, so the newest capsule stays in the buffer until its successor comes."""

    packet_len = EXPRESS_LEN
    latency_samples = EXPRESS_SAMPLES  # a capsule is decoded when the next one arrives
    _K = np.arange(EXPRESS_SAMPLES) / EXPRESS_SAMPLES

    def __init__(self) -> None:
        self._buf = bytearray()
        self._last_base: float | None = None

    def reset(self) -> None:
        self._buf.clear()
        self._last_base = None

    def feed(self, data: bytes) -> tuple[Measures, bool]:
        buf = self._buf
        buf.extend(data)
        n = len(buf) // EXPRESS_LEN
        if n < 2:
            return EMPTY, False
        a = np.frombuffer(bytes(buf[:n * EXPRESS_LEN]), dtype=np.uint8).reshape(n, EXPRESS_LEN)
        cs = np.bitwise_xor.reduce(a[:, 2:], axis=1)
        bad_rows = (((a[:, 0] & 0xF0) != 0xA0) | ((a[:, 1] & 0xF0) != 0x50)
                    | (cs != ((a[:, 0] & 0x0F) | ((a[:, 1] & 0x0F) << 4))))
        bad = bool(bad_rows.any())
        if bad:  # decode what came before the bad capsule; the stream is out of step after it
            n = int(np.argmax(bad_rows))
            a = a[:n]
            buf.clear()
            if n < 2:
                self._last_base = None
                return EMPTY, True
        else:
            del buf[:(n - 1) * EXPRESS_LEN]  # keep the newest capsule for its successor's angle
        c = a[:, 4:].reshape(n, 16, 5).astype(np.int32)
        dist = np.empty((n, 16, 2), dtype=np.int32)
        dist[:, :, 0] = (c[:, :, 0] >> 2) | (c[:, :, 1] << 6)
        dist[:, :, 1] = (c[:, :, 2] >> 2) | (c[:, :, 3] << 6)
        dq3 = np.empty((n, 16, 2), dtype=np.int32)  # angle compensation, sign-magnitude q3
        dq3[:, :, 0] = ((c[:, :, 4] & 0x0F) | ((c[:, :, 0] & 1) << 4)) * (1 - (c[:, :, 0] & 2))
        dq3[:, :, 1] = ((c[:, :, 4] >> 4) | ((c[:, :, 2] & 1) << 4)) * (1 - (c[:, :, 2] & 2))
        start = (a[:, 2] | ((a[:, 3].astype(np.int32) & 0x7F) << 8)) / 64.0
        span = (start[1:] - start[:-1]) % 360.0
        base = (start[:-1, None] + span[:, None] * self._K).ravel()
        angle = (base - dq3[:-1].reshape(-1) / 8.0) % 360.0
        base %= 360.0
        prev = np.empty_like(base)
        prev[0] = base[0] if self._last_base is None else self._last_base
        prev[1:] = base[:-1]
        self._last_base = None if bad else float(base[-1])
        d = dist[:-1].reshape(-1).astype(float)
        return Measures(angle, d, d > 0, base < prev - 180.0), bad  # new turn: the head passed 0°


class Revolution(NamedTuple):
    measures: Measures
    stamp: float  # time of the first beam
    period_s: float


class RevolutionAssembler:
    """Cut the sample stream into revolutions, each timed from its two boundary times.

    ``push(measures, t)`` takes a decoded chunk that finished arriving at clock time ``t``; a
    sample ``j`` places before the end of the chunk was measured about ``j`` sample periods
    earlier. The part before the first boundary after a reset is dropped (it is a partial turn).
    """

    def __init__(self, sample_period_s: float, latency_samples: int = 0) -> None:
        self.sample_period_s = float(sample_period_s)
        self.latency_samples = int(latency_samples)
        self._parts: list[Measures] = []
        self._start_t: float | None = None
        self._turns = 0

    def reset(self) -> None:
        self._parts = []
        self._start_t = None

    def push(self, m: Measures, t: float) -> list[Revolution]:
        out: list[Revolution] = []
        n = len(m)
        begin = 0
        for i in np.flatnonzero(m.new_rev):  # about one boundary per chunk: not a per-beam loop
            t_b = t - (n - int(i) + self.latency_samples) * self.sample_period_s
            if self._start_t is not None:
                self._parts.append(m.part(begin, int(i)))
                rev = Measures(*(np.concatenate(x) for x in zip(*self._parts, strict=True)))
                n_rev = max(len(rev), 1)
                measured = t_b - self._start_t
                if 0.0 < measured < 2.0:
                    # an alpha-beta filter: the read times jitter by up to a read interval, the
                    # sensor's sample rate does not
                    self._turns += 1
                    alpha = max(0.1, 1.0 / self._turns)
                    self.sample_period_s += alpha * (measured / n_rev - self.sample_period_s)
                    end = self._start_t + n_rev * self.sample_period_s
                    end += 0.3 * (t_b - end)
                else:
                    end = self._start_t + n_rev * self.sample_period_s
                out.append(Revolution(rev, self._start_t, end - self._start_t))
                t_b = end
            self._parts = []
            self._start_t = t_b
            begin = int(i)
        if self._start_t is not None and begin < n:
            self._parts.append(m.part(begin))
        return out


def device_to_laser_angles(angle_deg: np.ndarray, upside_down: bool) -> np.ndarray:
    """RPLidar clockwise degrees → CCW radians in the laser frame, wrapped to (-pi, pi].

    Mounted upside down, the sensor's clockwise is the robot's counter-clockwise.
    """
    rad = np.deg2rad(np.asarray(angle_deg, dtype=float))
    return wrap_angle(rad if upside_down else -rad)


# -------------------------------------------------------------------------------------------------
# the backend
# -------------------------------------------------------------------------------------------------
class RPLidarBackend(Lidar):
    """An RPLidar behind the :class:`drivers.base.Lidar` interface, with a reader thread."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        port: str = param(doc="serial port of the lidar's USB adapter")
        baudrate: int = param(115200, ge=9600, le=4_000_000)
        scan_mode: Literal["standard", "express"] = "standard"
        motor_control: Literal["auto", "dtr", "pwm"] = "auto"
        motor_pwm: int = param(660, ge=0, le=1023, doc="A2/A3 motor PWM duty")
        mount_x_m: float = param(0.0, ge=-5.0, le=5.0)
        mount_y_m: float = param(0.0, ge=-5.0, le=5.0)
        mount_yaw_rad: float = param(0.0, ge=-math.pi, le=math.pi, doc="the sensor's 0° heading in base_link")
        upside_down: bool = False
        range_min_m: float = param(0.15, ge=0, le=10.0)
        range_max_m: float = param(12.0, gt=0, le=100.0)
        stale_after_s: float = param(0.5, ge=0.01, le=10.0)
        timeout_s: float = param(0.5, gt=0, le=30.0, doc="serial read timeout for a reply")
        silence_restart_s: float = param(1.0, gt=0, le=60.0, doc="restart the scan after this long without a byte")
        coalesce_s: float = param(0.02, ge=0, le=0.05, doc="let bytes gather this long between reads")
        max_backlog_bytes: int = param(2048, ge=256, le=4000, doc="input-buffer overflow threshold")
        min_beams: int = param(50, ge=1, le=8192, doc="shorter revolutions are dropped")
        open_attempts: int = param(3, ge=1, le=100)
        reset_wait_s: float = param(2.0, ge=0, le=30.0)
        retry_backoff_s: float = param(0.2, gt=0, le=60.0)

        def check(self) -> None:
            if self.range_max_m <= self.range_min_m:
                raise Invalid("range_max_m", f"a number > range_min_m ({self.range_min_m:g})", self.range_max_m)

    def __init__(self, params: Params, deps: DriverDeps) -> None:
        super().__init__(deps.clock, deps.stale_or(params.stale_after_s))
        self.params = params
        self.mount = Pose2D(params.mount_x_m, params.mount_y_m, params.mount_yaw_rad)
        self._lidar: HardenedRPLidar | None = None
        self._device_info: dict | None = None
        self._device_health: tuple[str, int] | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._cond = threading.Condition()
        self._seq = 0
        self._taken = 0
        express = params.scan_mode == "express"
        self._decoder = ExpressDecoder() if express else StandardDecoder()
        self._assembler = RevolutionAssembler(1.0 / (4000.0 if express else 2000.0),
                                              self._decoder.latency_samples)
        self._scan_type = "express" if express else "normal"
        self.open_wait_s: float | None = None  # how long the device took to answer at open

    # lifecycle -----------------------------------------------------------------------------
    def _open(self) -> None:
        p = self.params
        last: Exception | None = None
        t_start = self.clock.now()
        self._stop.clear()
        for attempt in range(p.open_attempts):
            if attempt:  # a device still busy with a previous session gets a moment, growing
                self._stop.wait(p.retry_backoff_s * 2 ** (attempt - 1))
            try:
                if self._lidar is None:
                    self._connect()
                else:  # an unclean shutdown or a garbled reply: stop, disconnect, reconnect
                    self.count("reconnects")
                    self._reconnect()
                self._device().stop()  # the device may still be scanning for a previous process
                self._device_info = self._device().get_info()
                self._device_health = self._device().get_health()
                break
            except (RPLidarException, serial.SerialException) as e:
                last = e
                log.warning("lidar on %s: %s (attempt %d of %d)", p.port, e, attempt + 1, p.open_attempts)
            except OSError as e:
                self._disconnect()
                raise DeviceError(f"lidar on {p.port}: {e}") from None
        else:
            self._disconnect()
            raise DeviceError(f"lidar on {p.port}: no valid answer to GET_INFO/GET_HEALTH after "
                              f"{p.open_attempts} attempts over {self.clock.now() - t_start:.2f} s ({last})")
        status, code = self._device_health
        if status == "Error":  # protection stop: a reset may clear it
            log.warning("lidar: health Error (code 0x%04X): resetting the sensor", code)
            try:
                self._device().reset()
                self._device_health = status, code = self._device().get_health()
            except (RPLidarException, serial.SerialException) as e:
                self._disconnect()
                raise DeviceError(f"lidar on {p.port}: no answer after a reset: {e}") from None
            if status == "Error":
                self._disconnect()
                raise DeviceError(f"lidar on {p.port} reports health Error (code 0x{code:04X}) "
                                  f"even after a reset: hardware failure")
        self.open_wait_s = self.clock.now() - t_start
        log.info("lidar: %s, firmware %d.%02d, hardware %d, serial %s, health %s (code 0x%04X); "
                 "answered in %.2f s", model_name(self._device_info["model"]), *self._device_info["firmware"],
                 self._device_info["hardware"], self._device_info["serialnumber"], status, code,
                 self.open_wait_s)
        try:
            self._start_scan()
        except (RPLidarException, serial.SerialException, OSError) as e:
            self._disconnect()
            raise DeviceError(f"lidar on {p.port}: cannot start scanning: {e}") from None
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="rplidar-reader", daemon=True)
        self._thread.start()

    def _close(self) -> None:
        self._stop.set()
        lidar = self._lidar
        if lidar is not None and lidar._serial is not None and lidar._serial.is_open:
            try:
                lidar._serial.cancel_read()
            except Exception:  # the port may already be gone
                pass
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            if self._thread.is_alive():
                log.error("lidar: reader thread did not stop")
            self._thread = None
        if lidar is not None:
            try:
                lidar.stop()
                lidar.stop_motor()
            except (RPLidarException, serial.SerialException, OSError) as e:
                log.warning("lidar: could not stop the device cleanly: %s", e)
            self._disconnect()

    def _connect(self) -> None:
        p = self.params
        self._lidar = HardenedRPLidar(p.port, p.baudrate, p.timeout_s, motor_control=p.motor_control,
                                      motor_pwm=p.motor_pwm, reset_wait_s=p.reset_wait_s, count=self.count)

    def _device(self) -> HardenedRPLidar:
        """The connected device (called only between _connect and _disconnect)."""
        if self._lidar is None:
            raise RuntimeError("lidar: not connected")
        return self._lidar

    def _reconnect(self) -> None:
        lidar = self._device()
        try:
            lidar.stop()
        except (RPLidarException, serial.SerialException, OSError):
            pass
        lidar.disconnect()
        lidar.connect()  # reopening flushes the input

    def _disconnect(self) -> None:
        if self._lidar is not None:
            try:
                self._lidar.disconnect()
            except Exception:
                pass
            self._lidar = None

    def _start_scan(self) -> None:
        self._decoder.reset()
        self._assembler.reset()
        self._device().scanning[0] = False
        self._device().start_motor()
        self._device().start(self._scan_type)

    # information -----------------------------------------------------------------------------
    def _info(self) -> DeviceInfo:
        d = self._device_info
        if d is None:
            return DeviceInfo(model="RPLidar (not opened)")
        return DeviceInfo(model=model_name(d["model"]), firmware="%d.%02d" % d["firmware"],
                          hardware=str(d["hardware"]), serial=d["serialnumber"])

    def device_health(self) -> tuple[str, int] | None:
        """(status, error code) as last reported by the device (at open or at a restart)."""
        return self._device_health

    def errors_recovered(self) -> int:
        """Resynchronisations, restarts and reconnects so far."""
        c = self.counters()
        return sum(c.get(k, 0) for k in ("resyncs", "overflows", "silence_restarts", "reconnects",
                                          "pending_flushed"))

    def next_scan(self, timeout_s: float) -> LaserScan | None:
        """Wait up to ``timeout_s`` for a revolution newer than the last one returned here.

        Only the newest revolution is kept: a consumer that is slow skips turns, never lags.
        """
        with self._cond:
            if not self._cond.wait_for(lambda: self._seq > self._taken, timeout=timeout_s):
                return None
            self._taken = self._seq
            return self._scan

    # the reader thread -------------------------------------------------------------------------
    def _run(self) -> None:
        p = self.params
        last_rx = self.clock.now()
        restart: str | None = None
        failures = 0
        while not self._stop.is_set():
            if restart is not None:
                if self._restart(restart):
                    restart, failures = None, 0
                    last_rx = self.clock.now()
                else:
                    failures += 1
                    if failures % 5 == 0:
                        self._try_reconnect()
                    self._stop.wait(p.retry_backoff_s)
                continue
            try:
                data, backlog = self._read_chunk()
            except (serial.SerialException, OSError) as e:
                if self._stop.is_set():
                    break
                self.count("io_errors")
                self.mark_failed(f"serial port {p.port} failed: {e}")
                self._stop.wait(p.retry_backoff_s)
                self._try_reconnect()
                restart = "io_error"
                continue
            now = self.clock.now()
            if backlog:
                self.count("overflows")
                log.warning("lidar: %d bytes waiting in the input buffer (limit %d): dropping the "
                            "backlog and restarting the scan", backlog, p.max_backlog_bytes)
                restart, last_rx = "overflow", now
                continue
            if not data:
                if now - last_rx >= p.silence_restart_s:
                    self.count("silence_restarts")
                    log.warning("lidar: no data for %.2f s: restarting the scan", now - last_rx)
                    restart = "silence"
                continue
            last_rx = now
            self.count("bytes_read", len(data))
            m, bad = self._decoder.feed(data)
            for rev in self._assembler.push(m, now):
                self._publish(rev)
            if bad:
                self.count("resyncs")
                log.warning("lidar: corrupt measurement packet (stream out of step): stopping, "
                            "flushing and restarting the scan")
                restart = "resync"
            elif p.coalesce_s > 0:
                self._stop.wait(p.coalesce_s)  # let the next chunk gather

    def _read_chunk(self) -> tuple[bytes, int]:
        """(bytes, 0), or (b"", backlog) when the input buffer holds more than the limit.

        While data flows, the reader sleeps ``coalesce_s`` between reads and then takes all that
        is waiting: one wake-up per chunk, not one per byte or per packet (each wake-up of a
        thread costs more CPU on a Pi than decoding the chunk). When nothing is waiting it blocks
        in the port's read until a byte comes, the timeout passes or close() cancels it.
        """
        ser = self._device()._serial
        n = ser.in_waiting
        first = b""
        if n == 0:
            first = ser.read(1)
            if not first:
                return b"", 0
            n = ser.in_waiting
        if n > self.params.max_backlog_bytes:
            return b"", n
        return (first + ser.read(n)) if n else first, 0

    def _restart(self, reason: str) -> bool:
        """Stop, flush and start the scan again; False if the device did not answer."""
        lidar = self._device()
        try:
            lidar.stop()
            self._start_scan()
        except (RPLidarException, serial.SerialException, OSError) as e:
            self.count("restart_failures")
            if "hardware failure" in str(e):
                self.mark_failed(f"lidar reports a hardware failure: {e}")
            log.warning("lidar: restart after %s failed: %s", reason, e)
            return False
        self.count("restarts")
        self.mark_ok()
        return True

    def _try_reconnect(self) -> None:
        try:
            self._reconnect()
            self.count("reconnects")
        except (RPLidarException, serial.SerialException, OSError, DeviceBusy) as e:
            log.warning("lidar: reconnect to %s failed: %s", self.params.port, e)

    def _publish(self, rev: Revolution) -> None:
        m = rev.measures
        if len(m) < self.params.min_beams:
            self.count("short_revolutions")
            return
        p = self.params
        ranges = np.where(m.valid, m.dist_mm / 1000.0, np.nan)
        scan = LaserScan(stamp=rev.stamp, angles=device_to_laser_angles(m.angle_deg, p.upside_down),
                         ranges=ranges, time_offsets=np.arange(len(m)) * (rev.period_s / len(m)),
                         range_min=p.range_min_m, range_max=p.range_max_m, mount=self.mount)
        if self._publish_scan(scan):
            self.mark_ok()
            with self._cond:
                self._seq += 1
                self._cond.notify_all()
