"""Lidar scans of a :class:`~robotnav.sim.scene.Scene` from prescribed poses (no physics).

For tests and benchmarks that want "the scan the robot would see from here, moving like this":
beam ``i`` of a revolution starting at ``stamp`` is measured at ``stamp + i * period / beams``
from the base pose the trajectory gives at that moment (so motion skews the scan as on a spinning
lidar), against the scene's static grid and its moving shapes at that moment, in one compiled pass
(the simulator's :meth:`Scene.ranges`). The beam layout and the measurement model are the
simulated lidar's: angles ``-pi + (i + 1) * 2 pi / beams``; Gaussian range noise of
``range_noise_frac`` of the range; a dropout (NaN) with probability ``dropout_prob``; nothing
within ``range_max_m`` reads ``inf``, closer than ``range_min_m`` reads 0.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robotnav.core.types import ZERO_TWIST, LaserScan, Pose2D, Twist2D
from robotnav.sim.scene import Scene
from robotnav.sim.trajectories import ConstantTwist


@dataclasses.dataclass(frozen=True)
class LidarModel:
    """A spinning 2-D lidar: beam layout, revolution period, range limits, noise, mount."""

    beams: int = 720
    period_s: float = 0.1
    range_min_m: float = 0.15
    range_max_m: float = 12.0
    range_noise_frac: float = 0.01
    dropout_prob: float = 0.0
    mount: Pose2D = Pose2D()

    def angles(self) -> np.ndarray:
        """Beam angles in the laser frame, in (-pi, pi]."""
        return -math.pi + (np.arange(self.beams) + 1.0) * (2.0 * math.pi / self.beams)

    def time_offsets(self) -> np.ndarray:
        return np.arange(self.beams) * (self.period_s / self.beams)

    def noiseless(self) -> LidarModel:
        return dataclasses.replace(self, range_noise_frac=0.0, dropout_prob=0.0)

    def measure(self, true_ranges: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """What the sensor reports for true ranges (inf = no return): noise, dropouts, limits."""
        r = np.asarray(true_ranges, dtype=float)
        n = r.size
        hit = np.isfinite(r)
        meas = np.where(hit, r, np.inf)
        if self.range_noise_frac > 0.0:  # (no draws when off: a noiseless model leaves rng alone)
            meas = np.where(hit, r * (1.0 + self.range_noise_frac * rng.standard_normal(n)), np.inf)
        if self.dropout_prob > 0.0:
            meas[rng.random(n) < self.dropout_prob] = np.nan
        meas = np.where(hit & (meas > self.range_max_m), np.inf, meas)
        return np.where(hit & (meas < self.range_min_m), 0.0, meas)


def true_ranges_along(scene: Scene, stamp: float, trajectory, lidar: LidarModel) -> np.ndarray:
    """True ranges (no noise) of the revolution starting at ``stamp`` from ``trajectory``."""
    times = stamp + lidar.time_offsets()
    poses = np.asarray(trajectory.pose_array(times), dtype=float).reshape(-1, 3)
    history = np.column_stack([times, poses[:, 0], poses[:, 1], np.unwrap(poses[:, 2])])
    return scene.ranges(history, times, lidar.angles(), lidar.mount, lidar.range_max_m)


def scan_along(scene: Scene, stamp: float, trajectory, lidar: LidarModel = LidarModel(),
               rng: np.random.Generator | None = None) -> LaserScan:
    """One revolution starting at ``stamp``, the base following ``trajectory`` (see the module doc).

    ``trajectory`` has ``pose_array(times) -> (N, 3)`` (:mod:`robotnav.sim.trajectories`).
    """
    rng = np.random.default_rng(0) if rng is None else rng
    r = lidar.measure(true_ranges_along(scene, stamp, trajectory, lidar), rng)
    return LaserScan(stamp=float(stamp), angles=lidar.angles(), ranges=r,
                     time_offsets=lidar.time_offsets(), range_min=lidar.range_min_m,
                     range_max=lidar.range_max_m, mount=lidar.mount)


def scan_from(scene: Scene, stamp: float, pose_start: Pose2D, twist: Twist2D = ZERO_TWIST,
              lidar: LidarModel = LidarModel(), rng: np.random.Generator | None = None) -> LaserScan:
    """One revolution starting at ``stamp`` with the base at ``pose_start`` and holding ``twist``."""
    return scan_along(scene, stamp, ConstantTwist(pose_start, twist, stamp), lidar, rng)
