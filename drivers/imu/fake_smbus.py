"""A fake SMBus holding the register files of an MPU-9250 (or MPU-9255 / MPU-6500) and its AK8963.

It stands in for ``smbus2.SMBus`` (``read_byte_data``, ``write_byte_data``,
``read_i2c_block_data``, ``write_i2c_block_data``, ``close``) and behaves like the chips:

* power-on state and ``H_RESET`` (every MPU register back to its reset value, bypass off);
  ``SLEEP`` freezes the data registers;
* the data registers hold the motion source's values encoded with the configured full scales
  (big-endian int16, saturating), plus the die temperature;
* the AK8963 at 0x0C answers only with bypass on (``INT_PIN_CFG`` bit 1) and the MPU's I2C master
  off; otherwise, and on an MPU-6500 that has none, the transfer is NACKed: ``OSError(121)``;
* AK8963 modes: power-down, single, continuous 8/100 Hz, fuse-ROM access (ASA readable only
  then); 14/16-bit output; ``ST1.DRDY`` when a measurement is ready, ``DOR`` if one was missed,
  cleared by reading ``ST2``; ``ST2.HOFL`` on magnetic overflow (or when injected);
* errors: :meth:`fail_next` (the next N transfers fail with an errno), :meth:`unplug` / :meth:`plug`.

The motion source is a callable ``motion(t) -> (accel_mps2, gyro_radps, mag_T)`` giving the true
values in the chip's accelerometer/gyroscope frame at clock time ``t`` (``mag`` may be None), or
a :class:`ConstantMotion`. The simulator can pass its robot's state the same way.
"""

from __future__ import annotations

import collections
import errno
import os
from typing import Callable

import numpy as np

from drivers.imu import registers as R
from robotnav.core.clock import Clock, MonotonicClock

NACK = errno.EREMOTEIO  # 121: what the Linux I2C layer reports for a NACK


class ConstantMotion:
    """A chip at rest: gravity on +z, no rotation, a mid-latitude field."""

    def __init__(self, accel=(0.0, 0.0, R.GRAVITY_MPS2), gyro=(0.0, 0.0, 0.0),
                 mag: tuple[float, float, float] | None = (20e-6, 0.0, -40e-6)) -> None:
        self.accel = np.asarray(accel, dtype=float)
        self.gyro = np.asarray(gyro, dtype=float)
        self.mag = None if mag is None else np.asarray(mag, dtype=float)

    def __call__(self, t: float):
        return self.accel, self.gyro, self.mag


Motion = Callable[[float], tuple]


def _i2c_error(code: int) -> OSError:
    return OSError(code, os.strerror(code))


class FakeMpu9250:
    """An SMBus with an MPU-9250-family chip (and, if it has one, an AK8963) on it."""

    def __init__(self, motion: Motion | None = None, *, who_am_i: int = 0x71, address: int = 0x68,
                 magnetometer: bool | None = None, clock: Clock | None = None,
                 asa: tuple[int, int, int] = (176, 177, 165), noise_std=(0.0, 0.0, 0.0),
                 temperature_c: float = 25.0, asleep: bool = False, seed: int = 0) -> None:
        self.motion = motion or ConstantMotion()
        self.who_am_i = who_am_i
        self.address = address
        self.has_magnetometer = (who_am_i in R.CHIPS_WITH_MAGNETOMETER) if magnetometer is None else magnetometer
        self.clock = clock or MonotonicClock()
        self.asa = tuple(int(a) for a in asa)
        self.noise_std = tuple(float(s) for s in noise_std)
        self.temperature_c = float(temperature_c)
        self._rng = np.random.default_rng(seed)
        self.transfers: collections.Counter[str] = collections.Counter()
        self.closed = False
        self._fail: list[int] = []  # errnos for the next transfers
        self._unplugged: int | None = None
        self._hofl_pending = 0
        self.power_cycle()
        if asleep:
            self.mpu[R.PWR_MGMT_1] |= R.PWR_SLEEP

    # power and reset ---------------------------------------------------------------------------
    def power_cycle(self) -> None:
        """Power-on state of both chips (a brown-out, or a fresh board)."""
        self._reset_mpu()
        self._reset_ak()

    def _reset_mpu(self) -> None:
        self.mpu = bytearray(128)
        self.mpu[R.PWR_MGMT_1] = R.PWR_MGMT_1_RESET_VALUE
        self.mpu[R.WHO_AM_I] = self.who_am_i

    def _reset_ak(self) -> None:
        self.ak = bytearray(0x13)
        self.ak[R.AK_WIA] = R.AK_WIA_VALUE
        self.ak[R.AK_INFO] = 0x9A
        self._ak_next_t: float | None = None  # next measurement time in a continuous mode
        self._ak_latched = False

    @property
    def asleep(self) -> bool:
        return bool(self.mpu[R.PWR_MGMT_1] & R.PWR_SLEEP)

    @property
    def bypass_enabled(self) -> bool:
        return bool(self.mpu[R.INT_PIN_CFG] & R.INT_PIN_BYPASS_EN) and not (self.mpu[R.USER_CTRL] & R.USER_I2C_MST_EN)

    @property
    def mag_mode(self) -> int:
        return self.ak[R.AK_CNTL1] & 0x0F

    # error injection -----------------------------------------------------------------------------
    def fail_next(self, n: int = 1, err: int = NACK) -> None:
        """The next ``n`` transfers fail with ``OSError(err)`` (121 NACK, 5 EIO, ...)."""
        self._fail.extend([err] * n)

    def unplug(self, err: int = NACK) -> None:
        """Every transfer fails until :meth:`plug`."""
        self._unplugged = err

    def plug(self, power_cycled: bool = True) -> None:
        self._unplugged = None
        if power_cycled:
            self.power_cycle()

    def overflow_mag(self, n: int = 1) -> None:
        """The next ``n`` magnetometer measurements report HOFL (magnetic sensor overflow)."""
        self._hofl_pending += n

    # the SMBus interface -------------------------------------------------------------------------
    def read_byte_data(self, i2c_addr: int, register: int, force=None) -> int:
        return self._read(i2c_addr, register, 1)[0]

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int, force=None) -> list[int]:
        if not 1 <= length <= 32:
            raise ValueError("Desired block length over 32 bytes")
        return self._read(i2c_addr, register, length)

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force=None) -> None:
        self._write(i2c_addr, register, [value])

    def write_i2c_block_data(self, i2c_addr: int, register: int, data, force=None) -> None:
        self._write(i2c_addr, register, list(data))

    def close(self) -> None:
        self.closed = True

    # transfers -----------------------------------------------------------------------------------
    def _transfer(self, i2c_addr: int) -> str:
        self.transfers["total"] += 1
        if self._unplugged is not None:
            raise _i2c_error(self._unplugged)
        if self._fail:
            raise _i2c_error(self._fail.pop(0))
        if i2c_addr == self.address:
            return "mpu"
        if i2c_addr == R.AK8963_ADDRESS and self.has_magnetometer and self.bypass_enabled:
            return "ak"
        self.transfers["nack"] += 1
        raise _i2c_error(NACK)

    def _read(self, i2c_addr: int, register: int, length: int) -> list[int]:
        chip = self._transfer(i2c_addr)
        regs = range(register, register + length)
        if chip == "mpu":
            self.transfers["mpu_read"] += 1
            if any(R.ACCEL_XOUT_H <= r < R.ACCEL_XOUT_H + R.DATA_LEN for r in regs) and not self.asleep:
                self._sample_mpu()
            return [self.mpu[r] if r < len(self.mpu) else 0 for r in regs]
        self.transfers["ak_read"] += 1
        if R.AK_ST1 in regs:
            self._update_ak()
        fuse = self.mag_mode == R.AK_MODE_FUSE_ROM
        out = []
        for r in regs:
            if R.AK_ASAX <= r <= R.AK_ASAX + 2:
                out.append(self.asa[r - R.AK_ASAX] if fuse else 0)
            else:
                out.append(self.ak[r] if r < len(self.ak) else 0)
        if R.AK_ST2 in regs:  # reading ST2 ends the read: the next measurement may be latched
            self.ak[R.AK_ST1] = 0
            self._ak_latched = False
        return out

    def _write(self, i2c_addr: int, register: int, values: list[int]) -> None:
        chip = self._transfer(i2c_addr)
        for i, v in enumerate(values):
            r, v = register + i, int(v) & 0xFF
            if chip == "mpu":
                self.transfers["mpu_write"] += 1
                if r == R.PWR_MGMT_1 and v & R.PWR_H_RESET:
                    self._reset_mpu()
                elif r == R.WHO_AM_I:
                    pass  # read-only
                elif r < len(self.mpu):
                    self.mpu[r] = v
            else:
                self.transfers["ak_write"] += 1
                if r == R.AK_CNTL2 and v & R.AK_CNTL2_SRST:
                    self._reset_ak()
                elif r == R.AK_CNTL1:
                    self.ak[r] = v
                    self._ak_mode_changed()
                elif r in (R.AK_CNTL2,):
                    self.ak[r] = v

    # the chips' behaviour --------------------------------------------------------------------
    def _sample_mpu(self) -> None:
        accel, gyro, _ = self.motion(self.clock.now())
        sa, sg, _ = self.noise_std
        accel = np.asarray(accel, dtype=float) + (self._rng.normal(0, sa, 3) if sa else 0.0)
        gyro = np.asarray(gyro, dtype=float) + (self._rng.normal(0, sg, 3) if sg else 0.0)
        afs = (self.mpu[R.ACCEL_CONFIG] >> 3) & 0x3
        gfs = (self.mpu[R.GYRO_CONFIG] >> 3) & 0x3
        a_lsb = [v[1] for v in R.ACCEL_FULL_SCALE.values()][afs]
        g_lsb = [v[1] for v in R.GYRO_FULL_SCALE.values()][gfs]
        raw = np.concatenate([accel / R.GRAVITY_MPS2 * a_lsb,
                              [(self.temperature_c - R.TEMP_OFFSET_C) * R.TEMP_LSB_PER_C],
                              np.rad2deg(gyro) * g_lsb])
        raw = np.clip(np.round(raw), -32768, 32767).astype(">i2")
        self.mpu[R.ACCEL_XOUT_H:R.ACCEL_XOUT_H + R.DATA_LEN] = raw.tobytes()

    def _ak_mode_changed(self) -> None:
        mode = self.mag_mode
        now = self.clock.now()
        if mode in R.AK_MODE_RATE_HZ:
            self._ak_next_t = now + 1.0 / R.AK_MODE_RATE_HZ[mode]
        elif mode == R.AK_MODE_SINGLE:
            self._ak_next_t = now + 0.0072
        else:
            self._ak_next_t = None

    def _update_ak(self) -> None:
        """Latch the newest measurement if one is due (DRDY), noting a missed one (DOR)."""
        now = self.clock.now()
        mode = self.mag_mode
        if self._ak_next_t is None or now < self._ak_next_t:
            return
        if mode in R.AK_MODE_RATE_HZ:
            period = 1.0 / R.AK_MODE_RATE_HZ[mode]
            missed = int((now - self._ak_next_t) // period)
            self._ak_next_t += (missed + 1) * period
        else:  # single measurement: back to power-down
            missed = 0
            self.ak[R.AK_CNTL1] &= 0xF0
            self._ak_next_t = None
        dor = missed > 0 or self._ak_latched
        _, _, mag = self.motion(now)
        if mag is None:
            mag = np.zeros(3)
        sm = self.noise_std[2]
        mag = np.asarray(mag, dtype=float) + (self._rng.normal(0, sm, 3) if sm else 0.0)
        bit16 = bool(self.ak[R.AK_CNTL1] & R.AK_BIT_16)
        lsb = R.AK_T_PER_LSB_16 if bit16 else R.AK_T_PER_LSB_14
        limit = 32760 if bit16 else 8190
        in_ak = R.AK_TO_ACCEL.T @ mag  # the chip measures along its own axes
        raw = np.round(in_ak / (lsb * R.asa_factor(self.asa)))
        hofl = bool(np.any(np.abs(in_ak) > R.AK_RANGE_T)) or self._hofl_pending > 0
        if self._hofl_pending:
            self._hofl_pending -= 1
        raw = np.clip(raw, -limit, limit).astype("<i2")
        self.ak[R.AK_HXL:R.AK_HXL + 6] = raw.tobytes()
        self.ak[R.AK_ST1] = R.AK_ST1_DRDY | (R.AK_ST1_DOR if dor else 0)
        self.ak[R.AK_ST2] = (R.AK_ST2_HOFL if hofl else 0) | (R.AK_ST2_BITM if bit16 else 0)
        self._ak_latched = True
