"""The simulated IMU: gyro, accelerometer and magnetometer from the world's true motion.

Samples at ``rate_hz`` on a fixed schedule from the clock. Gyro: true yaw rate (about z) plus a
constant bias and white noise. Accelerometer: true body-frame acceleration (including the
centripetal term) plus gravity on z, bias and noise. Magnetometer: the earth field (world frame)
rotated into the body, then distorted as a real one is by the robot's iron and motors:
``m = soft_iron @ m_body + hard_iron + noise`` (soft iron row-major, 3 x 3).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from drivers.base import Imu
from robotnav.configschema import Invalid, param
from robotnav.types import DeviceInfo, ImuSample

GRAVITY_MPS2 = 9.80665


class SimImu(Imu):
    @dataclasses.dataclass(frozen=True)
    class Params:
        rate_hz: float = param(100.0, ge=10.0, le=1000.0)
        gyro_bias_radps: tuple[float, float, float] = (0.002, -0.001, 0.004)
        gyro_noise_radps: float = param(0.003, ge=0.0)
        accel_bias_mps2: tuple[float, float, float] = (0.05, -0.03, 0.08)
        accel_noise_mps2: float = param(0.03, ge=0.0)
        mag_field_t: tuple[float, float, float] = (2.2e-5, 0.0, -4.0e-5)
        mag_hard_iron_t: tuple[float, float, float] = (6.0e-6, -3.0e-6, 1.0e-6)
        mag_soft_iron: tuple[float, ...] = (1.08, 0.04, 0.0, 0.04, 0.93, 0.0, 0.0, 0.0, 1.0)
        mag_noise_t: float = param(3.0e-7, ge=0.0)
        stale_after_s: float = param(0.1, gt=0.0)

        def check(self) -> None:
            if len(self.mag_soft_iron) != 9:
                raise Invalid("mag_soft_iron", "a list of 9 numbers (3 x 3, row-major)",
                              len(self.mag_soft_iron))

    def __init__(self, params: Params, *, clock, world, rng: np.random.Generator | None = None,
                 **_) -> None:
        super().__init__(clock, params.stale_after_s)
        self.params = params
        self.world = world
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._dt = 1.0 / params.rate_hz
        self._next_k: int | None = None
        self._t0 = 0.0
        self._soft = np.array(params.mag_soft_iron, dtype=float).reshape(3, 3)

    def _open(self) -> None:
        self._t0 = self.clock.now()
        self._next_k = 0

    def _poll(self) -> None:
        if not self._opened or self._next_k is None:
            return
        now = self.clock.now()
        last_k = math.floor((now - self._t0) / self._dt + 1e-9)
        if last_k < self._next_k:
            return
        # a real IMU's FIFO holds about a second; older samples are gone
        first_k = max(self._next_k, last_k - int(self.params.rate_hz))
        ks = np.arange(first_k, last_k + 1)
        self._next_k = last_k + 1
        times = self._t0 + ks * self._dt
        m = self.world.motion_at(times)  # vx, vy, wz, ax, ay, yaw
        p = self.params
        n = times.size
        noise = self.rng.standard_normal((n, 9))
        gyro = np.zeros((n, 3))
        gyro[:, 2] = m[:, 2]
        gyro += np.asarray(p.gyro_bias_radps) + p.gyro_noise_radps * noise[:, 0:3]
        acc = np.zeros((n, 3))
        acc[:, 0], acc[:, 1], acc[:, 2] = m[:, 3], m[:, 4], GRAVITY_MPS2
        acc += np.asarray(p.accel_bias_mps2) + p.accel_noise_mps2 * noise[:, 3:6]
        fx, fy, fz = p.mag_field_t
        c, s = np.cos(m[:, 5]), np.sin(m[:, 5])
        mb = np.stack([c * fx + s * fy, -s * fx + c * fy, np.full(n, fz)], axis=-1)
        mag = mb @ self._soft.T + np.asarray(p.mag_hard_iron_t) + p.mag_noise_t * noise[:, 6:9]
        for i in range(n):  # a handful of samples per poll, each a value object
            self._publish_sample(ImuSample(stamp=float(times[i]), accel=acc[i], gyro=gyro[i],
                                           mag=mag[i]))

    def _identity(self) -> DeviceInfo:
        return DeviceInfo(model="simulated imu", firmware="sim", hardware="sim", serial="SIM")
