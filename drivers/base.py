"""The driver interfaces: one per device family (lidar, IMU, motor controller).

The pattern is python-can's ``recv()`` over ``_recv_internal()``: the public methods live here and
do the timestamping, validation, bad-data counting and staleness checks once; a backend implements
small hooks. A threaded backend pushes data with ``_publish_*`` from its reader thread; a backend
that produces data on demand (the simulator) overrides ``_poll()``, which the public getters call.

Every backend class has a ``Params`` frozen dataclass (its config keys) and is built as
``Backend(params, deps)``: ``deps`` is one :class:`DriverDeps`, the same type for every backend,
holding what the application hands the drivers (clock, random generator, the simulated world,
the safety layer's staleness limit, the robot's wheel limits, injected buses).
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import threading
from abc import ABC, abstractmethod
from typing import Any, Callable, Iterable, Protocol

import numpy as np

from robotnav.core.clock import Clock
from robotnav.core.types import DeviceHealth, DeviceInfo, ImuSample, LaserScan, Pose2D, WheelState

log = logging.getLogger(__name__)


def _finite(small: np.ndarray) -> bool:
    """Every element of a small vector (IMU axes, wheels) finite: per element, without numpy's
    per-call overhead (several microseconds for np.all(np.isfinite(v)), at 100s of samples/s)."""
    return all(map(math.isfinite, small.tolist()))


def _within(small: np.ndarray, limit: float) -> bool:
    """Every element finite and of magnitude at most ``limit`` (NaN fails the comparison)."""
    return all(abs(v) <= limit for v in small.tolist())


# What a device may plausibly report; anything beyond is corrupt data, counted and dropped before
# it can overflow or poison a filter (a finite 1e300 squared in the EKF is inf). Generous: the
# MPU9250's ranges are 16 g, 2000 deg/s and 4.9 mT; the wheels turn below 100 rad/s.
MAX_ACCEL_MPS2 = 1000.0
MAX_GYRO_RADPS = 200.0
MAX_MAG_T = 0.01
MAX_WHEEL_SPEED_RADPS = 1.0e4
MAX_ENCODER_COUNT = 1 << 62  # int64 with headroom for differences
MAX_SCAN_BEAMS = 100_000
MAX_SCAN_SPAN_S = 10.0  # a beam's time offset from the revolution's stamp


@dataclasses.dataclass(frozen=True)
class NoParams:
    """A backend with no configuration keys."""


class SimRobot(Protocol):
    """The simulated robot's wheel properties, as the simulated motor controller reads them."""

    @property
    def max_wheel_speed_radps(self) -> float: ...

    @property
    def encoder_counts_per_rev(self) -> int: ...


class SimWorld(Protocol):
    """What the simulated backends use of the simulated world (``robotnav.sim.World``), written
    here because the drivers may not import the simulator."""

    @property
    def robot(self) -> SimRobot: ...

    def add_step_hook(self, fn: Callable[[float], None]) -> None: ...

    def remove_step_hook(self, fn: Callable[[float], None]) -> None: ...

    def scan(self, times: np.ndarray, angles_laser: np.ndarray, mount: Pose2D,
             max_range_m: float) -> np.ndarray: ...

    def set_wheel_command(self, wheel_speeds_radps: Any) -> None: ...

    def encoder_counts(self) -> list[int]: ...

    def recent_states(self, k: int = 2) -> list[tuple]: ...

    def motion_at(self, times: Any) -> np.ndarray: ...


class SMBusLike(Protocol):
    """The part of smbus2.SMBus an I2C driver uses (``drivers.imu.fake_smbus`` has it too)."""

    def read_byte_data(self, i2c_addr: int, register: int, force: Any = None) -> int: ...

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int,
                            force: Any = None) -> list[int]: ...

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force: Any = None) -> None: ...

    def close(self) -> None: ...


@dataclasses.dataclass(frozen=True)
class DriverDeps:
    """Everything a backend is handed besides its ``Params``: one explicit object, the same type
    for every backend. A field left None means the backend's own default (its ``Params`` or the
    family's); a backend that needs a field it was not given (a simulated one without a world)
    raises a ValueError naming it."""

    clock: Clock
    rng: np.random.Generator | None = None  # simulated backends' noise; None: a fixed seed
    world: SimWorld | None = None  # the simulated world: sim backends only
    stale_after_s: float | None = None  # the safety layer's limit; None: the backend's Params
    max_wheel_speed_radps: float | None = None  # motors: the robot's wheel-speed limit
    counts_per_rev: int | None = None  # motors: encoder counts per wheel revolution
    smbus: SMBusLike | None = None  # I2C: an open bus (tests: FakeMpu9250); None opens /dev/i2c-N
    can_bus_factory: Callable[[], Any] | None = None  # CAN: makes the python-can bus; None: can.Bus
    threaded: bool = True  # False: sample on demand when a getter is called (deterministic tests)
    imu_calibration: Any = None  # IMU: an ImuCalibration from the config's calibration section; None: the backend's own

    def need_world(self, who: str) -> SimWorld:
        """The simulated world, or a ValueError naming the backend that needed it."""
        if self.world is None:
            raise ValueError(f"{who} needs the simulated world (DriverDeps.world)")
        return self.world

    def stale_or(self, default_s: float) -> float:
        """The staleness limit: the one handed in, else ``default_s`` (the backend's Params)."""
        return default_s if self.stale_after_s is None else float(self.stale_after_s)


class Driver:
    """Lifecycle, counters, failure state and staleness shared by every driver."""

    Params: type = NoParams
    family = "device"

    def __init__(self, clock: Clock, stale_after_s: float) -> None:
        self.clock = clock
        self.stale_after_s = float(stale_after_s)
        self._lock = threading.Lock()
        self._counters: collections.Counter[str] = collections.Counter()
        self._last_rx: float | None = None  # clock time of the newest accepted datum
        self._failure: str | None = None
        self._opened = False

    # lifecycle -----------------------------------------------------------------------------
    def open(self) -> None:
        """Open the device (idempotent). Raises DeviceError if it cannot be opened."""
        if not self._opened:
            self._open()
            self._opened = True

    def close(self) -> None:
        """Stop and release the device (idempotent, never raises for an already-gone device)."""
        if self._opened:
            self._opened = False
            try:
                self._close()
            except Exception:  # closing a vanished device must not mask the original problem
                log.exception("%s: error while closing", self.family)

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _open(self) -> None:
        """Backend hook: open ports, start threads."""

    def _close(self) -> None:
        """Backend hook: stop threads (joining them) and close ports."""

    def _poll(self) -> None:
        """Backend hook: produce data on demand (simulated backends)."""

    # health --------------------------------------------------------------------------------
    def count(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._counters[name] += n

    def counters(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counters)

    def mark_failed(self, reason: str) -> None:
        """Report the device unusable (the safety layer stops the robot); logged once per change."""
        with self._lock:
            changed = self._failure != reason
            self._failure = reason
        if changed:
            log.warning("%s failed: %s", self.family, reason)

    def mark_ok(self) -> None:
        with self._lock:
            was = self._failure
            self._failure = None
        if was is not None:
            log.info("%s recovered (was: %s)", self.family, was)

    def _touch(self) -> None:
        self._last_rx = self.clock.now()

    def health(self) -> DeviceHealth:
        now = self.clock.now()
        with self._lock:
            last, failure, counters = self._last_rx, self._failure, dict(self._counters)
        age = None if last is None else now - last
        stale = age is None or age > self.stale_after_s
        if failure is not None:
            status = failure
        elif age is None:
            status = "no data yet"
        elif stale:
            status = f"stale: no data for {age:.3f} s (limit {self.stale_after_s:g} s)"
        else:
            status = "ok"
        return DeviceHealth(ok=failure is None and not stale, stale=stale, age_s=age,
                            status=status, counters=counters)


class Lidar(Driver):
    """A 2-D scanning lidar: the newest full revolution, in the laser frame."""

    family = "lidar"

    def __init__(self, clock: Clock, stale_after_s: float = 0.5) -> None:
        super().__init__(clock, stale_after_s)
        self._scan: LaserScan | None = None

    def latest_scan(self) -> LaserScan | None:
        """The newest full revolution, or None before the first one."""
        self._poll()
        with self._lock:
            return self._scan

    def info(self) -> DeviceInfo:
        return self._info()

    def _info(self) -> DeviceInfo:
        return DeviceInfo(model=type(self).__name__)

    def _publish_scan(self, scan: LaserScan) -> bool:
        """Validate and store a revolution; a bad one is counted and dropped. Ranges may be
        NaN, inf or out of [range_min, range_max]: those beams are invalid, not the scan."""
        if (not 0 < len(scan) <= MAX_SCAN_BEAMS or not math.isfinite(scan.stamp)
                or not (math.isfinite(scan.range_min) and math.isfinite(scan.range_max))
                or not np.all(np.isfinite(scan.angles))
                or not np.all(np.abs(scan.time_offsets) <= MAX_SCAN_SPAN_S)):
            self.count("bad_scans")
            return False
        with self._lock:
            self._scan = scan
            self._counters["scans"] += 1
        self._touch()
        return True


class Imu(Driver):
    """An inertial measurement unit: samples since the last read, in the robot frame."""

    family = "imu"

    def __init__(self, clock: Clock, stale_after_s: float = 0.1, queue_len: int = 256) -> None:
        super().__init__(clock, stale_after_s)
        self._samples: collections.deque[ImuSample] = collections.deque(maxlen=queue_len)
        self._latest: ImuSample | None = None
        self.has_magnetometer = True

    def read_samples(self) -> list[ImuSample]:
        """All samples since the previous call (oldest first; the queue keeps the newest)."""
        self._poll()
        with self._lock:
            out = list(self._samples)
            self._samples.clear()
        return out

    def latest_sample(self) -> ImuSample | None:
        self._poll()
        with self._lock:
            return self._latest

    def identity(self) -> DeviceInfo:
        return self._identity()

    def _identity(self) -> DeviceInfo:
        return DeviceInfo(model=type(self).__name__)

    def _publish_sample(self, sample: ImuSample) -> bool:
        ok = (_within(sample.accel, MAX_ACCEL_MPS2) and _within(sample.gyro, MAX_GYRO_RADPS)
              and math.isfinite(sample.stamp))
        if ok and sample.mag is not None and not _within(sample.mag, MAX_MAG_T):
            sample = dataclasses.replace(sample, mag=None)
            self.count("bad_mag")
        if not ok:
            self.count("bad_samples")
            return False
        with self._lock:
            self._samples.append(sample)
            self._latest = sample
            self._counters["samples"] += 1
        self._touch()
        return True


class MotorController(Driver, ABC):
    """The motor MCU: four wheel-speed commands in, wheel state (encoders, speeds) out."""

    family = "motors"

    def __init__(self, clock: Clock, max_wheel_speed_radps: float, stale_after_s: float = 0.2) -> None:
        super().__init__(clock, stale_after_s)
        self.max_wheel_speed_radps = float(max_wheel_speed_radps)
        self._state: WheelState | None = None

    def command(self, wheel_speeds_radps: Iterable[float]) -> None:
        """Command four wheel speeds (rad/s, WHEEL_ORDER). Non-finite input commands a stop."""
        w_in = wheel_speeds_radps
        if type(w_in) is np.ndarray and w_in.ndim == 1 and w_in.dtype == np.float64:
            w = w_in.copy()  # the kinematics' wheel speeds: as below, without the list
        else:
            w = np.asarray(list(wheel_speeds_radps), dtype=float)
        if w.shape != (4,) or not _finite(w):
            self.count("bad_commands")
            log.warning("motors: refusing command %r; stopping instead", w.tolist())
            self._send_stop()
            return
        peak = max(map(abs, w.tolist()))  # every one finite: np.max(np.abs(w)), without numpy's calls
        if peak > self.max_wheel_speed_radps:
            self.count("clipped_commands")
            w = w * (self.max_wheel_speed_radps / peak)  # scale together: keeps the direction
        self._send_command(w)
        self.count("commands")

    def stop(self) -> None:
        """Stop all wheels now."""
        self._send_stop()
        self.count("stops")

    def latest_state(self) -> WheelState | None:
        self._poll()
        with self._lock:
            return self._state

    def link_health(self) -> DeviceHealth:
        return self.health()

    def _publish_wheels(self, stamp: float, encoder_counts: Iterable[int | float],
                        wheel_speeds_radps: Iterable[float]) -> bool:
        """Validate raw device values, then build and store the state: counts that are not whole
        numbers or would overflow int64, and a non-finite stamp or speed, are counted and dropped
        (a WheelState built from them would raise mid-run)."""
        counts, speeds = list(encoder_counts), list(wheel_speeds_radps)
        ok = (len(counts) == 4 and len(speeds) == 4 and isinstance(stamp, (int, float))
              and all(isinstance(c, (int, np.integer)) or (isinstance(c, (float, np.floating))
                                                            and math.isfinite(c) and c == int(c))
                      for c in counts)
              and all(abs(int(c)) <= MAX_ENCODER_COUNT for c in counts))
        if not ok:
            self.count("bad_states")
            return False
        try:
            state = WheelState(stamp=float(stamp), encoder_counts=np.array([int(c) for c in counts], dtype=np.int64),
                               wheel_speeds_radps=np.array(speeds, dtype=float))
        except (TypeError, ValueError, OverflowError):
            self.count("bad_states")
            return False
        return self._publish_state(state)

    def _publish_state(self, state: WheelState) -> bool:
        if (not _within(state.wheel_speeds_radps, MAX_WHEEL_SPEED_RADPS) or not math.isfinite(state.stamp)
                or not _within(state.encoder_counts, MAX_ENCODER_COUNT)):
            self.count("bad_states")
            return False
        with self._lock:
            self._state = state
            self._counters["states"] += 1
        self._touch()
        return True

    @abstractmethod
    def _send_command(self, wheel_speeds_radps: np.ndarray) -> None:
        """Backend hook: send a validated, clipped command."""

    @abstractmethod
    def _send_stop(self) -> None:
        """Backend hook: stop the wheels."""
