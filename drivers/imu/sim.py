"""The simulated IMU: gyro, accelerometer and magnetometer from the world's true motion.

Samples at ``rate_hz`` on a fixed schedule from the clock. Gyro: true yaw rate (about z) plus a
constant bias and white noise. Accelerometer: true body-frame acceleration (including the
centripetal term) plus gravity on z, bias and noise. Magnetometer: the earth field (world frame)
rotated into the body, then distorted as a real one is by the robot's iron and motors:
``m = soft_iron @ m_body + hard_iron + noise`` (soft iron row-major, 3 x 3).

Like the real driver's reader thread, sampling happens beside the control loop: after every
physics step (a world step hook) the samples whose time has come are taken from the world's true
motion (interpolated between the last two physics steps) and published; ``read_samples()`` only
picks them up. Bias and noise are drawn a block of samples at a time (one generator call).

The biases and the magnetometer's distortion are the world's ``sim.truth`` where it gives them,
else these Params; a calibration handed in (``DriverDeps.imu_calibration``, from the config's
``calibration`` section) is applied to the samples as the MPU9250 driver applies its own.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from drivers.base import DriverDeps, Imu
from robotnav.core.configschema import Invalid, param
from robotnav.core.types import DeviceInfo, ImuSample

GRAVITY_MPS2 = 9.80665


class SimImu(Imu):
    @dataclasses.dataclass(frozen=True)
    class Params:
        rate_hz: float = param(100.0, ge=10.0, le=1000.0)
        gyro_bias_radps: tuple[float, float, float] = (0.002, -0.001, 0.004)
        gyro_noise_radps: float = param(0.003, ge=0.0, le=10.0)
        accel_bias_mps2: tuple[float, float, float] = (0.05, -0.03, 0.08)
        accel_noise_mps2: float = param(0.03, ge=0.0, le=100.0)
        mag_field_t: tuple[float, float, float] = (2.2e-5, 0.0, -4.0e-5)
        mag_hard_iron_t: tuple[float, float, float] = (6.0e-6, -3.0e-6, 1.0e-6)
        mag_soft_iron: tuple[float, ...] = (1.08, 0.04, 0.0, 0.04, 0.93, 0.0, 0.0, 0.0, 1.0)
        mag_noise_t: float = param(3.0e-7, ge=0.0, le=1e-3)
        stale_after_s: float = param(0.1, ge=0.005, le=10.0)

        def check(self) -> None:
            if len(self.mag_soft_iron) != 9:
                raise Invalid("mag_soft_iron", "a list of 9 numbers (3 x 3, row-major)",
                              len(self.mag_soft_iron))

    def __init__(self, params: Params, deps: DriverDeps) -> None:
        super().__init__(deps.clock, deps.stale_or(params.stale_after_s))
        self.params = params
        self.world = deps.need_world("the simulated imu")
        self.rng = deps.rng if deps.rng is not None else np.random.default_rng(0)
        self._dt = 1.0 / params.rate_hz
        self._next_k: int | None = None
        self._t0 = 0.0
        # the errors as they really are: the world's sim.truth where it says, else these Params
        truth = getattr(self.world, "truth", None)
        soft = np.array(params.mag_soft_iron, dtype=float).reshape(3, 3)
        self._gyro_bias = np.asarray(params.gyro_bias_radps, dtype=float)
        self._accel_bias = np.asarray(params.accel_bias_mps2, dtype=float)
        hard = np.asarray(params.mag_hard_iron_t, dtype=float)
        if truth is not None:
            soft = np.asarray(truth.pick("mag_soft_iron", soft), dtype=float).reshape(3, 3)
            self._gyro_bias = np.asarray(truth.pick("gyro_bias_radps", self._gyro_bias), dtype=float)
            self._accel_bias = np.asarray(truth.pick("accel_bias_mps2", self._accel_bias), dtype=float)
            if truth.mag_hard_iron_uT is not None:
                hard = np.asarray(truth.mag_hard_iron_uT, dtype=float) * 1e-6
        self._soft = soft
        # what the stack believes (the config's calibration section), applied as the real driver does
        self.calibration = deps.imu_calibration
        self._block: list[list[float]] = []  # bias + noise of the coming samples, 9 per sample
        self._block_i = 0
        fx, fy, fz = params.mag_field_t
        # the earth field in the body is (c fx + s fy, -s fx + c fy, fz) with c, s of the yaw,
        # so the mean reading is A c + B s + C
        soft = self._soft
        self._mag_cos = (soft @ np.array([fx, fy, 0.0])).tolist()
        self._mag_sin = (soft @ np.array([fy, -fx, 0.0])).tolist()
        self._mag_const = (soft @ np.array([0.0, 0.0, fz]) + hard).tolist()

    def _open(self) -> None:
        self._t0 = self.clock.now()
        self._next_k = 0
        self.world.add_step_hook(self._on_step)

    def _close(self) -> None:
        self.world.remove_step_hook(self._on_step)
        self._next_k = None

    def _offsets(self) -> list[float]:
        """Bias plus white noise of the next sample (gyro, accel, mag), drawn in blocks."""
        if self._block_i >= len(self._block):
            p = self.params
            scale = np.repeat([p.gyro_noise_radps, p.accel_noise_mps2, p.mag_noise_t], 3)
            bias = np.concatenate([self._gyro_bias, self._accel_bias, np.zeros(3)])
            self._block = (bias + scale * self.rng.standard_normal((256, 9))).tolist()
            self._block_i = 0
        row = self._block[self._block_i]
        self._block_i += 1
        return row

    def _on_step(self, t: float) -> None:
        """After a physics step at ``t``: publish the samples due by ``t``."""
        if self._next_k is None:
            return
        last_k = math.floor((t - self._t0) / self._dt + 1e-9)
        if last_k < self._next_k:
            return
        # a real IMU's FIFO holds about a second; older samples are gone
        first_k = max(self._next_k, last_k - int(self.params.rate_hz))
        self._next_k = last_k + 1
        a, b = self.world.recent_states(2)
        mc, ms, m0 = self._mag_cos, self._mag_sin, self._mag_const
        for k in range(first_k, last_k + 1):  # one sample per step at the usual rates
            ts = self._t0 + k * self._dt
            if a[0] <= ts <= b[0] and a[0] < b[0]:  # within the last physics step: interpolate
                f = (ts - a[0]) / (b[0] - a[0])
                wz, ax, ay = a[6] + f * (b[6] - a[6]), a[7] + f * (b[7] - a[7]), a[8] + f * (b[8] - a[8])
                yaw = a[3] + f * (b[3] - a[3])
            else:  # an unusual step size: look further back in the pose history
                _, _, wz, ax, ay, yaw = self.world.motion_at([ts])[0].tolist()
            o = self._offsets()
            c, s = math.cos(yaw), math.sin(yaw)
            gyro = np.array((o[0], o[1], wz + o[2]))
            acc = np.array((ax + o[3], ay + o[4], GRAVITY_MPS2 + o[5]))
            mag = np.array((mc[0] * c + ms[0] * s + m0[0] + o[6], mc[1] * c + ms[1] * s + m0[1] + o[7],
                            mc[2] * c + ms[2] * s + m0[2] + o[8]))
            cal = self.calibration
            if cal is not None:
                gyro, acc, mag = cal.gyro(gyro), cal.accel(acc), cal.mag(mag)
            self._publish_sample(ImuSample(stamp=ts, accel=acc, gyro=gyro, mag=mag))

    def _identity(self) -> DeviceInfo:
        return DeviceInfo(model="simulated imu", firmware="sim", hardware="sim", serial="SIM")
