"""The fake SMBus behaves like an MPU-9250 + AK8963 register file."""

from __future__ import annotations

import errno

import numpy as np
import pytest

from drivers.imu import registers as R
from drivers.imu.fake_smbus import ConstantMotion, FakeMpu9250
from robotnav.core.clock import SimClock

MPU = 0x68
AK = R.AK8963_ADDRESS


def s16be(b, i):
    return int(np.frombuffer(bytes(b[i:i + 2]), ">i2")[0])


def s16le(b, i):
    return int(np.frombuffer(bytes(b[i:i + 2]), "<i2")[0])


@pytest.mark.parametrize("who", [0x71, 0x73, 0x70])
def test_who_am_i_variants(who):
    assert FakeMpu9250(who_am_i=who).read_byte_data(MPU, R.WHO_AM_I) == who


def test_wrong_address_is_nacked():
    bus = FakeMpu9250()
    with pytest.raises(OSError) as e:
        bus.read_byte_data(0x69, R.WHO_AM_I)
    assert e.value.errno == errno.EREMOTEIO


def test_magnetometer_answers_only_through_bypass():
    bus = FakeMpu9250()
    with pytest.raises(OSError) as e:
        bus.read_byte_data(AK, R.AK_WIA)
    assert e.value.errno == 121
    bus.write_byte_data(MPU, R.INT_PIN_CFG, R.INT_PIN_BYPASS_EN)
    assert bus.read_byte_data(AK, R.AK_WIA) == 0x48
    bus.write_byte_data(MPU, R.USER_CTRL, R.USER_I2C_MST_EN)  # the MPU's own master takes the bus
    with pytest.raises(OSError):
        bus.read_byte_data(AK, R.AK_WIA)
    bus.write_byte_data(MPU, R.USER_CTRL, 0)
    bus.write_byte_data(MPU, R.PWR_MGMT_1, R.PWR_H_RESET)  # a reset turns bypass off again
    with pytest.raises(OSError):
        bus.read_byte_data(AK, R.AK_WIA)


def test_mpu6500_has_no_magnetometer_even_in_bypass():
    bus = FakeMpu9250(who_am_i=0x70)
    bus.write_byte_data(MPU, R.INT_PIN_CFG, R.INT_PIN_BYPASS_EN)
    with pytest.raises(OSError):
        bus.read_byte_data(AK, R.AK_WIA)


def test_asa_is_readable_only_in_fuse_rom_mode():
    bus = FakeMpu9250(asa=(150, 128, 100))
    bus.write_byte_data(MPU, R.INT_PIN_CFG, R.INT_PIN_BYPASS_EN)
    assert bus.read_i2c_block_data(AK, R.AK_ASAX, 3) == [0, 0, 0]
    bus.write_byte_data(AK, R.AK_CNTL1, R.AK_MODE_FUSE_ROM)
    assert bus.read_i2c_block_data(AK, R.AK_ASAX, 3) == [150, 128, 100]


def test_full_scale_scaling_and_saturation():
    bus = FakeMpu9250(ConstantMotion(accel=(R.GRAVITY_MPS2, 3 * R.GRAVITY_MPS2, 0.0), gyro=(np.radians(100), 0, 0)))
    b = bus.read_i2c_block_data(MPU, R.ACCEL_XOUT_H, 14)  # reset: ±2 g, ±250 °/s
    assert s16be(b, 0) == 16384 and s16be(b, 2) == 32767  # 3 g saturates at ±2 g
    assert s16be(b, 8) == 13100
    bus.write_byte_data(MPU, R.ACCEL_CONFIG, 3 << 3)  # ±16 g
    bus.write_byte_data(MPU, R.GYRO_CONFIG, 3 << 3)  # ±2000 °/s
    b = bus.read_i2c_block_data(MPU, R.ACCEL_XOUT_H, 14)
    assert s16be(b, 0) == 2048 and s16be(b, 2) == 6144 and s16be(b, 8) == 1640


def test_sleep_freezes_the_data_registers():
    motion = ConstantMotion(accel=(0, 0, R.GRAVITY_MPS2))
    bus = FakeMpu9250(motion)
    bus.write_byte_data(MPU, R.PWR_MGMT_1, R.PWR_SLEEP)
    motion.accel = np.array([R.GRAVITY_MPS2, 0, 0])
    b = bus.read_i2c_block_data(MPU, R.ACCEL_XOUT_H, 14)
    assert s16be(b, 0) == 0  # asleep since reset: nothing was ever sampled
    bus.write_byte_data(MPU, R.PWR_MGMT_1, R.PWR_CLKSEL_AUTO)
    assert s16be(bus.read_i2c_block_data(MPU, R.ACCEL_XOUT_H, 14), 0) == 16384


def test_ak8963_axes_follow_the_datasheet_orientation():
    clock = SimClock()
    bus = FakeMpu9250(ConstantMotion(mag=(30e-6, 0.0, 45e-6)), clock=clock, asa=(128, 128, 128))
    bus.write_byte_data(MPU, R.INT_PIN_CFG, R.INT_PIN_BYPASS_EN)
    bus.write_byte_data(AK, R.AK_CNTL1, R.AK_BIT_16 | R.AK_MODE_CONT_100HZ)
    clock.advance(0.011)
    b = bus.read_i2c_block_data(AK, R.AK_ST1, 8)
    # a field along the accelerometer's +x shows on the AK8963's y; along +z, on its -z
    assert (s16le(b, 1), s16le(b, 3), s16le(b, 5)) == (0, 200, -300)


def test_drdy_dor_st2_and_hofl():
    clock = SimClock()
    bus = FakeMpu9250(clock=clock)
    bus.write_byte_data(MPU, R.INT_PIN_CFG, R.INT_PIN_BYPASS_EN)
    bus.write_byte_data(AK, R.AK_CNTL1, R.AK_BIT_16 | R.AK_MODE_CONT_100HZ)
    assert bus.read_byte_data(AK, R.AK_ST1) & R.AK_ST1_DRDY == 0  # nothing measured yet
    clock.advance(0.0105)
    b = bus.read_i2c_block_data(AK, R.AK_ST1, 8)
    assert b[0] == R.AK_ST1_DRDY and b[7] == R.AK_ST2_BITM
    assert bus.read_byte_data(AK, R.AK_ST1) == 0  # ST2 was read: DRDY cleared
    clock.advance(0.025)  # two measurements, one never read
    b = bus.read_i2c_block_data(AK, R.AK_ST1, 8)
    assert b[0] == R.AK_ST1_DRDY | R.AK_ST1_DOR
    bus.overflow_mag(1)
    clock.advance(0.01)
    b = bus.read_i2c_block_data(AK, R.AK_ST1, 8)
    assert b[7] & R.AK_ST2_HOFL


def test_error_injection():
    bus = FakeMpu9250()
    bus.fail_next(2, errno.EIO)
    for _ in range(2):
        with pytest.raises(OSError) as e:
            bus.read_byte_data(MPU, R.WHO_AM_I)
        assert e.value.errno == errno.EIO
    assert bus.read_byte_data(MPU, R.WHO_AM_I) == 0x71
    bus.unplug()
    with pytest.raises(OSError):
        bus.read_byte_data(MPU, R.WHO_AM_I)
    bus.plug()
    assert bus.read_byte_data(MPU, R.WHO_AM_I) == 0x71
