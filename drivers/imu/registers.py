"""MPU-9250 / MPU-9255 / MPU-6500 and AK8963 registers, declared once.

The driver (:mod:`drivers.imu.mpu9250`) and the fake bus (:mod:`drivers.imu.fake_smbus`) both
use these names; the transport (an SMBus object) is separate. Sources: the InvenSense MPU-9250
register map (RM-MPU-9250A-00) and the AKM AK8963 datasheet.
"""

from __future__ import annotations

import numpy as np

GRAVITY_MPS2 = 9.80665

# --- MPU-9250 (accelerometer, gyroscope) -------------------------------------------------------
MPU_ADDRESSES = (0x68, 0x69)  # AD0 low / high

SMPLRT_DIV = 0x19
CONFIG = 0x1A  # DLPF_CFG [2:0]
GYRO_CONFIG = 0x1B  # GYRO_FS_SEL [4:3], FCHOICE_B [1:0]
ACCEL_CONFIG = 0x1C  # ACCEL_FS_SEL [4:3]
ACCEL_CONFIG2 = 0x1D  # ACCEL_FCHOICE_B [3], A_DLPFCFG [2:0]
INT_PIN_CFG = 0x37
INT_ENABLE = 0x38
INT_STATUS = 0x3A
ACCEL_XOUT_H = 0x3B  # accel x, y, z; temperature; gyro x, y, z: 14 bytes, big-endian int16
TEMP_OUT_H = 0x41
GYRO_XOUT_H = 0x43
DATA_LEN = 14
USER_CTRL = 0x6A
PWR_MGMT_1 = 0x6B
PWR_MGMT_2 = 0x6C
WHO_AM_I = 0x75

PWR_H_RESET = 0x80
PWR_SLEEP = 0x40
PWR_CLKSEL_AUTO = 0x01  # the PLL when ready, else the internal oscillator
PWR_MGMT_1_RESET_VALUE = 0x01
INT_PIN_BYPASS_EN = 0x02  # the host sees the AK8963 directly on the bus
USER_I2C_MST_EN = 0x20  # the MPU's own I2C master; must be off for bypass

CHIPS = {0x71: "MPU9250", 0x73: "MPU9255", 0x70: "MPU6500"}
CHIPS_WITH_MAGNETOMETER = (0x71, 0x73)

INTERNAL_RATE_HZ = 1000.0  # with the DLPF on (DLPF_CFG 1..6)
# full scale → (FS_SEL bits, LSB per unit)
ACCEL_FULL_SCALE = {2: (0, 16384.0), 4: (1, 8192.0), 8: (2, 4096.0), 16: (3, 2048.0)}  # LSB/g
GYRO_FULL_SCALE = {250: (0, 131.0), 500: (1, 65.5), 1000: (2, 32.8), 2000: (3, 16.4)}  # LSB/(°/s)
# gyro bandwidth (Hz) → DLPF_CFG; the accelerometer's A_DLPFCFG of the same index is close
DLPF_CFG = {184: 1, 92: 2, 41: 3, 20: 4, 10: 5, 5: 6}
TEMP_LSB_PER_C = 333.87
TEMP_OFFSET_C = 21.0

# --- AK8963 (magnetometer), reachable at 0x0C through bypass ---------------------------------
AK8963_ADDRESS = 0x0C
AK_WIA = 0x00
AK_WIA_VALUE = 0x48
AK_INFO = 0x01
AK_ST1 = 0x02  # DRDY [0], DOR [1]
AK_HXL = 0x03  # x, y, z: little-endian int16, then ST2
AK_ST2 = 0x09  # HOFL [3], BITM [4]; reading it ends a data read
AK_CNTL1 = 0x0A  # MODE [3:0], BIT [4] (1 = 16-bit)
AK_CNTL2 = 0x0B  # SRST [0]
AK_ASAX = 0x10  # sensitivity adjustment x, y, z (fuse ROM; readable in fuse-ROM mode)

AK_ST1_DRDY = 0x01
AK_ST1_DOR = 0x02
AK_ST2_HOFL = 0x08
AK_ST2_BITM = 0x10
AK_MODE_POWER_DOWN = 0x00
AK_MODE_SINGLE = 0x01
AK_MODE_CONT_8HZ = 0x02
AK_MODE_CONT_100HZ = 0x06
AK_MODE_FUSE_ROM = 0x0F
AK_BIT_16 = 0x10
AK_CNTL2_SRST = 0x01
AK_MODE_RATE_HZ = {AK_MODE_CONT_8HZ: 8.0, AK_MODE_CONT_100HZ: 100.0}
AK_T_PER_LSB_16 = 0.15e-6  # tesla per LSB in 16-bit output
AK_T_PER_LSB_14 = 0.6e-6
AK_RANGE_T = 4912e-6


def asa_factor(asa) -> np.ndarray:
    """Fuse-ROM sensitivity adjustment: H_adj = H * ((ASA - 128) * 0.5 / 128 + 1)."""
    return (np.asarray(asa, dtype=float) - 128.0) * 0.5 / 128.0 + 1.0


# The AK8963 axes, in the accelerometer/gyroscope frame (MPU-9250 datasheet, orientation of axes):
# its x is the accel's y, its y the accel's x, and its z points the other way.
AK_TO_ACCEL = np.array([[0.0, 1.0, 0.0],
                        [1.0, 0.0, 0.0],
                        [0.0, 0.0, -1.0]])
