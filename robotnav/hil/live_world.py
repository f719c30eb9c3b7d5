"""The simulated world as the emulators see it: one world, shared by their threads and the loop,
stepped to the real clock whenever anyone looks at it.

:class:`LiveWorld` holds the world behind one lock and, on every access, first steps the physics
(fixed steps of ``1 / sim.physics_rate_hz``) up to the clock's present: a wheel command takes
effect at the moment it arrives, and a lidar beam is cast from the pose at the moment it is
measured, without a physics thread to pace or starve. The feeds turn it into what each emulator
serves:

* :class:`LidarFeed` is the RPLidar emulator's ``ranges_at(directions, times)``: each sample
  ray-cast from the true pose at its own time (per-beam timing), with the simulated lidar's
  range noise and dropouts;
* :class:`ImuFeed` is the fake SMBus's motion source: the true body acceleration, yaw rate and
  the earth's field in the chip's frame, with the simulated IMU's biases, iron distortion (its
  noise is the fake's ``noise_std``);
* :class:`WorldFirmware` is the MCU emulator's firmware contract (watchdog, e-stop latch, status,
  version, parameters) with the world's wheels as its motors: the set-points it accepts drive the
  physics' wheels, its encoders and speeds are the physics' own.
"""

from __future__ import annotations

import contextlib
import math
import threading
from typing import Iterator

import numpy as np

from drivers.imu.sim import GRAVITY_MPS2, SimImu
from drivers.motors.emulator import BoardConfig, McuFirmware
from robotnav.core.clock import Clock
from robotnav.core.types import Pose2D
from robotnav.sim.world import World

TWO_PI = 2.0 * math.pi


class LiveWorld:
    """A :class:`World` stepped to ``clock.now()`` on every access, behind one lock."""

    def __init__(self, world: World, clock: Clock) -> None:
        self.world = world
        self.clock = clock
        self._lock = threading.RLock()
        self._t0 = world.t
        self._n = 0  # physics steps taken
        self.max_catch_up_steps = 0  # the most steps one access had to take (a stall's length)

    def _sync(self) -> None:
        n_target = math.floor((self.clock.now() - self._t0) / self.world.dt_s + 1e-9)
        k = n_target - self._n
        if k > self.max_catch_up_steps:
            self.max_catch_up_steps = k
        while self._n < n_target:
            self._n += 1
            self.world.step()

    @contextlib.contextmanager
    def now(self) -> Iterator[World]:
        """``with live.now() as world:`` the world as of the present, held for the block."""
        with self._lock:
            self._sync()
            yield self.world


class LidarFeed:
    """Ranges of the RPLidar emulator's samples, each cast at its own time from the true pose.

    ``directions``: CCW radians in the sensor's upright frame (the emulator's convention); the
    laser frame is that, mirrored when the sensor is mounted upside down. Noise and dropouts are
    the simulated lidar's (``drivers.lidar.sim``): Gaussian, ``noise_frac`` of the range, and a
    beam lost with probability ``dropout_prob``. No return is NaN."""

    def __init__(self, live: LiveWorld, mount: Pose2D, *, upside_down: bool = False,
                 max_range_m: float = 12.0, noise_frac: float = 0.01, dropout_prob: float = 0.01,
                 rng: np.random.Generator | None = None) -> None:
        self.live = live
        self.mount = mount
        self.sign = -1.0 if upside_down else 1.0
        self.max_range_m = float(max_range_m)
        self.noise_frac = float(noise_frac)
        self.dropout_prob = float(dropout_prob)
        self.rng = rng if rng is not None else np.random.default_rng(0)

    def __call__(self, directions: np.ndarray, times: np.ndarray) -> np.ndarray:
        angles = self.sign * np.asarray(directions, dtype=float)
        times = np.asarray(times, dtype=float)
        with self.live.now() as world:
            r = world.scan(times, angles, self.mount, self.max_range_m)
        r = np.where(np.isfinite(r), r, np.nan)
        if self.noise_frac > 0:
            r = r * (1.0 + self.noise_frac * self.rng.standard_normal(r.shape))
        if self.dropout_prob > 0:
            r = np.where(self.rng.random(r.shape) < self.dropout_prob, np.nan, r)
        return r


class ImuFeed:
    """The fake MPU-9250's motion source: ``feed(t) -> (accel, gyro, mag)`` in the chip's frame.

    The values are the simulated IMU's (``drivers.imu.sim``, its default Params: biases, the earth
    field, hard and soft iron) from the world's true motion at ``t``; ``chip_to_base`` is the
    driver's ``mount_rpy_rad`` as a rotation matrix (values are turned into the chip's frame, and
    the driver turns them back)."""

    def __init__(self, live: LiveWorld, chip_to_base: np.ndarray | None = None,
                 params: SimImu.Params | None = None) -> None:
        self.live = live
        p = params or SimImu.Params()
        self.params = p
        self._to_chip = (np.eye(3) if chip_to_base is None else np.asarray(chip_to_base, dtype=float)).T
        self._soft = np.array(p.mag_soft_iron, dtype=float).reshape(3, 3)
        self._field = np.array(p.mag_field_t, dtype=float)
        self._hard = np.array(p.mag_hard_iron_t, dtype=float)
        self._gyro_bias = np.array(p.gyro_bias_radps, dtype=float)
        self._accel_bias = np.array(p.accel_bias_mps2, dtype=float)

    @property
    def noise_std(self) -> tuple[float, float, float]:
        """(accel, gyro, mag) white noise, for the fake's ``noise_std``."""
        p = self.params
        return (p.accel_noise_mps2, p.gyro_noise_radps, p.mag_noise_t)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        with self.live.now() as world:
            _, _, wz, ax, ay, yaw = world.motion_at([t])[0].tolist()
        c, s = math.cos(yaw), math.sin(yaw)
        fx, fy, fz = self._field
        m_body = np.array((c * fx + s * fy, -s * fx + c * fy, fz))
        mag = self._soft @ m_body + self._hard
        accel = np.array((ax, ay, GRAVITY_MPS2)) + self._accel_bias
        gyro = np.array((0.0, 0.0, wz)) + self._gyro_bias
        rc = self._to_chip
        return rc @ accel, rc @ gyro, rc @ mag


class WorldFirmware(McuFirmware):
    """The MCU's firmware contract with the simulated robot's wheels as its motors.

    The host's set-points (zero once the watchdog trips, while a fault or the e-stop latches,
    after STOP) become the world's wheel command when they change; the encoder counts are the
    world's wheel angles since this firmware booted, at the counts-per-revolution the host set;
    the reported speeds are the world's wheel speeds. The firmware's own motor model is unused."""

    def __init__(self, board: BoardConfig | None = None, now: float | None = None, *,
                 live: LiveWorld) -> None:
        self.live = live
        super().__init__(board, now)
        with live.now() as world:
            self._angle0 = np.array(world.wheel_angles_rad())  # a reboot starts counting from 0
            world.set_wheel_command([0.0] * 4)
        self._sent: tuple[float, ...] = (0.0,) * 4

    def rebooted(self, board: BoardConfig | None = None) -> WorldFirmware:
        return WorldFirmware(board or self.board, live=self.live)

    def _step(self, dt: float) -> None:
        target = tuple(self.setpoint.tolist()) if self._drive_enabled() else (0.0,) * 4
        if target != self._sent:
            self._sent = target
            with self.live.now() as world:
                world.set_wheel_command(target)

    def _counts(self) -> np.ndarray:
        with self.live.now() as world:
            angle = np.array(world.wheel_angles_rad())
        return np.floor((angle - self._angle0) / TWO_PI * self.params["counts_per_rev"]).astype(np.int64)

    def _emit_sample(self, t: float) -> None:
        with self.live.now() as world:
            self.omega = np.array(world.wheel_speeds_radps)
        super()._emit_sample(t)
