"""The ``mpu9250`` backend: an MPU-9250 / MPU-9255 / MPU-6500 IMU on I2C, through smbus2.

The SMBus object is injected (``Mpu9250(params, DriverDeps(clock, smbus=fake))``); with
``smbus=None`` the driver opens ``smbus2.SMBus(params.bus)`` itself. Registers live in :mod:`drivers.imu.registers`.

* **Probe**: WHO_AM_I 0x71 is an MPU-9250, 0x73 an MPU-9255, 0x70 an MPU-6500 (no magnetometer:
  said plainly, and the driver runs without one); anything else is a DeviceError naming the value.
* **Setup**: reset, wake on the PLL, DLPF, sample-rate divider and full scales from Params.
* **Reading**: one 14-byte burst from ACCEL_XOUT_H (accel, temperature, gyro).
* **Magnetometer**: the AK8963 through bypass (INT_PIN_CFG = 0x02, I2C master off): WIA 0x48, the
  fuse-ROM sensitivity adjustment (ASA), 16-bit continuous 100 Hz (CNTL1 0x16); each read runs from
  ST1 through ST2, and samples with HOFL (overflow) are dropped. Its axes are turned into the
  accel/gyro frame (x↔y swapped, z negated). A sample carries ``mag`` only when a fresh
  measurement was read (None otherwise), so no reading is counted twice.
* **Output**: SI units (m/s², rad/s, T), rotated into base_link by ``mount_rpy_rad`` and
  calibrated (:mod:`drivers.imu.calibration`): a ``calibration_file``'s terms are in the chip's
  frame and applied before the rotation; the config's calibration section (``robotnav calibrate
  imu``, measured on the robot) is in base_link and applied after it.
* **Sampling**: a thread at ``rate_hz`` (timestamps from the injected clock). With
  ``DriverDeps(threaded=False)`` the driver samples on demand instead (one sample per period of the clock,
  when a getter is called): deterministic tests and single-threaded simulation.
* **One owner**: when the driver opens the bus itself, it first claims the bus address for this
  process (:func:`drivers.devlock.claim_i2c`, a lock file in ``lock_dir``): a second robotnav or
  probe on the same chip gets DeviceBusy naming the holder (exit 2) instead of interleaved
  register writes. An injected bus (a test's fake) is the caller's and is not claimed.
* **Errors**: an I2C error (OSError: 121 NACK, 5 EIO, ...) is counted; after
  ``max_consecutive_errors`` in a row the IMU is reported failed (the stack degrades to odometry
  only and the log says so), and the chip is re-initialised every ``retry_after_s`` until it answers.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import pathlib
import threading
from typing import Literal

import numpy as np

from drivers.base import DriverDeps, Imu, SMBusLike
from drivers.devlock import FileLock, claim_i2c
from drivers.imu import registers as R
from drivers.imu.calibration import NO_CALIBRATION, ImuCalibration, load_calibration
from robotnav.core.configschema import Invalid, param
from robotnav.core.errors import DeviceError
from robotnav.core.types import DeviceInfo, ImuSample

log = logging.getLogger(__name__)


class Mpu9250(Imu):
    """An MPU-9250-family IMU behind the :class:`drivers.base.Imu` interface."""

    @dataclasses.dataclass(frozen=True)
    class Params:
        bus: int = param(1, ge=0, le=255, doc="I2C bus number: /dev/i2c-N")
        address: int = param(0x68, doc="0x68 (AD0 low) or 0x69")
        rate_hz: float = param(100.0, ge=1, le=200, doc="sampling rate of the thread")
        dlpf_hz: Literal[5, 10, 20, 41, 92, 184] = 41
        accel_range_g: Literal[2, 4, 8, 16] = 4
        gyro_range_dps: Literal[250, 500, 1000, 2000] = 500
        use_magnetometer: bool = True
        mount_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
        calibration_file: pathlib.Path | None = None
        max_consecutive_errors: int = param(5, ge=1, le=1000)
        retry_after_s: float = param(1.0, gt=0, le=60.0)
        stale_after_s: float = param(0.1, ge=0.005, le=10.0)
        reset_wait_s: float = param(0.1, ge=0, le=5.0, doc="wait after H_RESET")
        lock_dir: str = param("", doc="where the bus-address lock file goes (empty: /run/lock if "
                                      "writable, else the temporary directory)")

        def check(self) -> None:
            if self.address not in R.MPU_ADDRESSES:
                raise Invalid("address", "0x68 or 0x69", hex(self.address))
            if any(not math.isfinite(a) or abs(a) > 2 * math.pi for a in self.mount_rpy_rad):
                raise Invalid("mount_rpy_rad", "three angles in radians within ±2π", list(self.mount_rpy_rad))

    def __init__(self, params: Params, deps: DriverDeps) -> None:
        super().__init__(deps.clock, deps.stale_or(params.stale_after_s))
        self.params = params
        self._bus: SMBusLike | None = deps.smbus
        self._owns_bus = deps.smbus is None
        self.threaded = deps.threaded
        # Two frames of calibration. The config's calibration section (robotnav calibrate imu) is
        # measured in base_link and applied after the mount rotation; it wins over
        # ``calibration_file``, whose terms are in the chip's frame and applied before it.
        self.calibration: ImuCalibration = (deps.imu_calibration if deps.imu_calibration is not None
                                            else load_calibration(params.calibration_file)
                                            if params.calibration_file else NO_CALIBRATION)
        self.calibration_frame: Literal["chip", "base_link"] = (
            "base_link" if deps.imu_calibration is not None else "chip")
        from scipy.spatial.transform import Rotation  # here: importing the driver stays cheap

        self._rot = Rotation.from_euler("xyz", params.mount_rpy_rad).as_matrix()  # chip → base_link
        self._a_scale = R.GRAVITY_MPS2 / R.ACCEL_FULL_SCALE[params.accel_range_g][1]
        self._g_scale = math.radians(1.0) / R.GYRO_FULL_SCALE[params.gyro_range_dps][1]
        self._divider = max(0, min(255, round(R.INTERNAL_RATE_HZ / params.rate_hz) - 1))
        self._want_config = (R.GYRO_FULL_SCALE[params.gyro_range_dps][0] << 3,
                             R.ACCEL_FULL_SCALE[params.accel_range_g][0] << 3)  # GYRO_CONFIG, ACCEL_CONFIG
        self.chip: str | None = None
        self.who_am_i: int | None = None
        self.has_magnetometer = False
        self.temperature_c: float | None = None
        self._mag_scale = np.zeros(3)
        self._errors_in_row = 0
        self._mag_errors_in_row = 0
        self._reinitialised = False
        self._since_check = 0
        self._failed = False
        self._next_retry_t = 0.0
        self._next_sample_t: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._claim: FileLock | None = None

    @property
    def where(self) -> str:
        return f"imu at I2C bus {self.params.bus} address 0x{self.params.address:02X}"

    @property
    def device_rate_hz(self) -> float:
        """The chip's output data rate: 1 kHz / (1 + SMPLRT_DIV)."""
        return R.INTERNAL_RATE_HZ / (1 + self._divider)

    # lifecycle ---------------------------------------------------------------------------------
    def _open(self) -> None:
        if self._bus is None:
            import smbus2  # only when the real bus is used

            self._claim = claim_i2c("imu", self.params.bus, self.params.address, self.params.lock_dir or None)
            try:
                self._bus = smbus2.SMBus(self.params.bus)
            except OSError as e:
                self._release_claim()
                raise DeviceError(f"{self.where}: cannot open /dev/i2c-{self.params.bus}: {e.strerror or e}") from None
            self._owns_bus = True
        try:
            self._init_device()
        except OSError as e:
            self._release_bus()
            raise DeviceError(f"{self.where}: no answer ({_describe(e)}); check wiring, bus and address") from None
        except DeviceError:
            self._release_bus()
            raise
        self._next_sample_t = self.clock.now()
        if self.threaded:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="mpu9250-sampler", daemon=True)
            self._thread.start()

    def _close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            if self._thread.is_alive():
                log.error("imu: sampling thread did not stop")
            self._thread = None
        try:  # leave the chips powered down
            if self.has_magnetometer:
                self._i2c().write_byte_data(R.AK8963_ADDRESS, R.AK_CNTL1, R.AK_MODE_POWER_DOWN)
            self._i2c().write_byte_data(self.params.address, R.PWR_MGMT_1, R.PWR_SLEEP)
        except OSError as e:
            log.debug("imu: could not power down: %s", e)
        self._release_bus()

    def _i2c(self) -> SMBusLike:
        """The open bus (called only between _open and _release_bus)."""
        if self._bus is None:
            raise RuntimeError(f"{self.where}: the I2C bus is not open")
        return self._bus

    def _release_bus(self) -> None:
        if self._owns_bus and self._bus is not None:
            try:
                self._bus.close()
            except OSError:
                pass
            self._bus = None
        self._release_claim()

    def _release_claim(self) -> None:
        claim, self._claim = self._claim, None
        if claim is not None:
            claim.release()

    def _identity(self) -> DeviceInfo:
        if self.chip is None:
            return DeviceInfo(model="MPU9250 (not opened)")
        mag = "AK8963 magnetometer" if self.has_magnetometer else "no magnetometer"
        return DeviceInfo(model=f"{self.chip} ({mag})", hardware=f"WHO_AM_I 0x{self.who_am_i:02X}")

    # setup -----------------------------------------------------------------------------------
    def _init_device(self) -> None:
        """Probe, reset and configure the chip (and the magnetometer). Raises OSError or DeviceError."""
        p, bus, a = self.params, self._i2c(), self.params.address
        who = bus.read_byte_data(a, R.WHO_AM_I)
        chip = R.CHIPS.get(who)
        if chip is None:
            known = ", ".join(f"0x{k:02X} ({v})" for k, v in R.CHIPS.items())
            raise DeviceError(f"{self.where}: WHO_AM_I reads 0x{who:02X}, not a supported chip (expected {known})")
        self.who_am_i, self.chip = who, chip
        bus.write_byte_data(a, R.PWR_MGMT_1, R.PWR_H_RESET)
        if p.reset_wait_s > 0:
            self._stop.wait(p.reset_wait_s)
        bus.write_byte_data(a, R.PWR_MGMT_1, R.PWR_CLKSEL_AUTO)  # awake, on the PLL
        bus.write_byte_data(a, R.PWR_MGMT_2, 0x00)  # every axis on
        dlpf = R.DLPF_CFG[p.dlpf_hz]
        bus.write_byte_data(a, R.CONFIG, dlpf)
        bus.write_byte_data(a, R.SMPLRT_DIV, self._divider)
        bus.write_byte_data(a, R.GYRO_CONFIG, R.GYRO_FULL_SCALE[p.gyro_range_dps][0] << 3)
        bus.write_byte_data(a, R.ACCEL_CONFIG, R.ACCEL_FULL_SCALE[p.accel_range_g][0] << 3)
        bus.write_byte_data(a, R.ACCEL_CONFIG2, dlpf)
        got = tuple(bus.read_i2c_block_data(a, R.GYRO_CONFIG, 2))
        want = self._want_config
        if got != want:
            raise DeviceError(f"{self.where}: configuration did not stick (read back {got}, wrote {want})")
        self.has_magnetometer = False
        if who not in R.CHIPS_WITH_MAGNETOMETER:
            log.info("imu: %s found (WHO_AM_I 0x%02X). It has no magnetometer: running without one.", chip, who)
        elif not p.use_magnetometer:
            log.info("imu: %s found; magnetometer disabled by config (use_magnetometer: false)", chip)
        else:
            self.has_magnetometer = self._init_magnetometer()
        log.info("imu: %s ready: %g Hz output, ±%d g, ±%d °/s, DLPF %d Hz, magnetometer %s",
                 chip, self.device_rate_hz, p.accel_range_g, p.gyro_range_dps, p.dlpf_hz,
                 "on" if self.has_magnetometer else "off")

    def _init_magnetometer(self) -> bool:
        """Bypass on, check WIA, read ASA in fuse-ROM mode, start 16-bit 100 Hz. False if absent."""
        bus, a = self._i2c(), self.params.address
        bus.write_byte_data(a, R.USER_CTRL, 0x00)  # the MPU's I2C master off, or bypass does nothing
        bus.write_byte_data(a, R.INT_PIN_CFG, R.INT_PIN_BYPASS_EN)
        try:
            wia = bus.read_byte_data(R.AK8963_ADDRESS, R.AK_WIA)
        except OSError as e:
            log.warning("imu: %s without a magnetometer: the AK8963 does not answer at 0x0C through "
                        "bypass (%s). Running without it.", self.chip, _describe(e))
            return False
        if wia != R.AK_WIA_VALUE:
            log.warning("imu: magnetometer WIA reads 0x%02X, expected 0x48 (AK8963). Running without it.", wia)
            return False
        bus.write_byte_data(R.AK8963_ADDRESS, R.AK_CNTL1, R.AK_MODE_POWER_DOWN)
        bus.write_byte_data(R.AK8963_ADDRESS, R.AK_CNTL1, R.AK_MODE_FUSE_ROM)
        asa = bus.read_i2c_block_data(R.AK8963_ADDRESS, R.AK_ASAX, 3)
        bus.write_byte_data(R.AK8963_ADDRESS, R.AK_CNTL1, R.AK_MODE_POWER_DOWN)
        bus.write_byte_data(R.AK8963_ADDRESS, R.AK_CNTL1, R.AK_BIT_16 | R.AK_MODE_CONT_100HZ)
        self._mag_scale = R.asa_factor(asa) * R.AK_T_PER_LSB_16
        log.info("imu: AK8963 magnetometer found (ASA %s), 16-bit continuous 100 Hz", list(asa))
        return True

    # sampling ------------------------------------------------------------------------------------
    def _run(self) -> None:
        period = 1.0 / self.params.rate_hz
        next_t = self.clock.now()
        while not self._stop.is_set():
            try:
                self._step()
            except Exception as e:  # a bug must not kill sampling silently
                log.exception("imu: sampling failed")
                self.mark_failed(f"imu driver error: {e}; the stack degrades to odometry only")
            next_t += period
            now = self.clock.now()
            if now > next_t + period:  # fell behind (a stall): skip, never burst
                self.count("overruns")
                next_t = now
            self.clock.sleep_until(next_t)

    def _poll(self) -> None:
        if self.threaded or not self._opened or self._next_sample_t is None:
            return
        now = self.clock.now()
        if now + 1e-9 >= self._next_sample_t:
            nxt = self._next_sample_t + 1.0 / self.params.rate_hz
            self._next_sample_t = nxt if nxt > now else now + 1.0 / self.params.rate_hz  # no bursts
            self._step()

    def _step(self) -> None:
        """One sampling step: read and publish a sample, or retry a failed chip when due."""
        now = self.clock.now()
        if self._failed:
            if now >= self._next_retry_t:
                self._retry(now)
            return
        try:
            sample = self._read_sample(now)
        except _Reinitialised:
            return
        except OSError as e:
            self.count("i2c_errors")
            self._errors_in_row += 1
            if self._errors_in_row >= self.params.max_consecutive_errors:
                self._failed = True
                self._next_retry_t = now + self.params.retry_after_s
                reason = (f"{self.where}: {self._errors_in_row} consecutive I2C errors (last: {_describe(e)}); "
                          f"the stack degrades to odometry only; retrying every {self.params.retry_after_s:g} s")
                log.error("imu: %s", reason)
                self.mark_failed(reason)
            return
        self._errors_in_row = 0
        self._publish_sample(sample)

    def _retry(self, now: float) -> None:
        self.count("reinit_attempts")
        try:
            self._init_device()
        except (OSError, DeviceError) as e:
            self._next_retry_t = now + self.params.retry_after_s
            log.debug("imu: still not answering: %s", e)
            return
        self._failed = False
        self._errors_in_row = 0
        self.count("recoveries")
        self.mark_ok()

    def _config_intact(self) -> bool:
        """Does the chip still hold the full scales we set? (A reset or brown-out clears them.)"""
        got = self._i2c().read_i2c_block_data(self.params.address, R.GYRO_CONFIG, 2)
        return tuple(got) == self._want_config

    def _reinitialise(self, why: str) -> None:
        log.warning("imu: %s: re-initialising", why)
        self.count("reinits")
        self._mag_errors_in_row = 0
        self._reinitialised = True  # the sample in hand was read with settings the chip had lost
        try:
            self._init_device()
        except (OSError, DeviceError) as e:
            log.warning("imu: re-initialisation failed: %s", e)

    def _read_sample(self, now: float) -> ImuSample:
        self._reinitialised = False
        self._since_check += 1
        if self._since_check >= self.params.rate_hz:  # about once a second
            self._since_check = 0
            if not self._config_intact():
                self._reinitialise("the chip lost its configuration (reset or brown-out)")
                raise _Reinitialised()
        raw = self._i2c().read_i2c_block_data(self.params.address, R.ACCEL_XOUT_H, R.DATA_LEN)
        v = np.frombuffer(bytes(raw), dtype=">i2").astype(float)
        accel, gyro = v[0:3] * self._a_scale, v[4:7] * self._g_scale
        self.temperature_c = v[3] / R.TEMP_LSB_PER_C + R.TEMP_OFFSET_C
        mag = self._read_mag() if self.has_magnetometer else None
        if self._reinitialised:
            raise _Reinitialised()
        cal, rot = self.calibration, self._rot
        if self.calibration_frame == "chip":
            accel, gyro = rot @ cal.accel(accel), rot @ cal.gyro(gyro)
            mag = None if mag is None else rot @ cal.mag(mag)
        else:
            accel, gyro = cal.accel(rot @ accel), cal.gyro(rot @ gyro)
            mag = None if mag is None else cal.mag(rot @ mag)
        return ImuSample(stamp=now, accel=accel, gyro=gyro, mag=mag)

    def _read_mag(self) -> np.ndarray | None:
        """A fresh magnetometer reading in the accel/gyro frame (T), or None."""
        try:
            b = self._i2c().read_i2c_block_data(R.AK8963_ADDRESS, R.AK_ST1, 8)  # ST1, data, ST2
        except OSError as e:
            self.count("mag_errors")
            self._mag_errors_in_row += 1
            # The MPU answers but the AK8963 does not. If the MPU lost its configuration (a reset
            # or brown-out), bypass is off and the full scales are wrong too: set it all up again.
            if self._mag_errors_in_row == 1 and not self._config_intact():
                self._reinitialise("the MPU lost its configuration (reset or brown-out)")
            elif self._mag_errors_in_row >= self.params.max_consecutive_errors:
                self._reinitialise(f"the magnetometer stopped answering ({_describe(e)})")
            return None
        self._mag_errors_in_row = 0
        if not b[0] & R.AK_ST1_DRDY:
            return None
        if b[7] & R.AK_ST2_HOFL:
            self.count("mag_overflows")
            return None
        if b[0] & R.AK_ST1_DOR:
            self.count("mag_overruns")
        raw = np.frombuffer(bytes(b[1:7]), dtype="<i2").astype(float)
        return R.AK_TO_ACCEL @ (raw * self._mag_scale)


class _Reinitialised(Exception):
    """The chip was found reset and set up again: the sample in hand is not trustworthy."""


def _describe(e: OSError) -> str:
    return f"errno {e.errno}, {e.strerror}" if e.errno is not None else str(e)
