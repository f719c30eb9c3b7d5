"""Synthetic worlds and scans for perception tests and benchmarks (no simulator needed).

A world is an :class:`OccupancyGrid` (walls, boxes) plus analytic moving circles. A scan is cast
beam by beam at the beam's own time: the robot moves with a constant body twist during the
revolution and the circles move at constant velocity, as a real spinning lidar sees them. Ranges
get Gaussian noise with a standard deviation proportional to the range.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robotnav.core.types import ZERO_TWIST, LaserScan, Pose2D, Twist2D
from robotnav.maps.grid import OccupancyGrid
from robotnav.perception.scan_points import arc_deltas
from robotnav.sim.raycast import raycast


def room(width_m: float = 10.0, height_m: float = 8.0, resolution_m: float = 0.05,
         wall_m: float = 0.1, boxes: tuple[tuple[float, float, float, float], ...] = ()) -> OccupancyGrid:
    """A walled rectangle with its lower-left corner at the origin; ``boxes`` = (cx, cy, sx, sy)."""
    nx, ny = int(round(width_m / resolution_m)), int(round(height_m / resolution_m))
    occ = np.zeros((ny, nx), dtype=bool)
    w = max(1, int(round(wall_m / resolution_m)))
    occ[:w, :] = occ[-w:, :] = True
    occ[:, :w] = occ[:, -w:] = True
    grid = OccupancyGrid(occ, resolution_m, name="synthetic room")
    for b in boxes:
        grid = with_box(grid, b[:2], b[2:])
    return grid


def with_box(grid: OccupancyGrid, centre, size) -> OccupancyGrid:
    """``grid`` with an axis-aligned box (centre (x, y), size (sx, sy), metres) made occupied."""
    (cx, cy), (sx, sy) = centre, size
    ix0, iy0 = grid.world_to_cell(np.array([cx - sx / 2, cy - sy / 2]))
    ix1, iy1 = grid.world_to_cell(np.array([cx + sx / 2, cy + sy / 2]))
    occ = np.array(grid.occupied)
    occ[max(0, iy0):iy1 + 1, max(0, ix0):ix1 + 1] = True
    return grid.with_occupied(occ)


@dataclasses.dataclass(frozen=True)
class MovingCircle:
    """A round obstacle at (x, y) at time 0, moving at constant (vx, vy)."""

    x: float
    y: float
    vx: float
    vy: float
    radius: float

    def at(self, t) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return np.stack([self.x + self.vx * t, self.y + self.vy * t], axis=-1)

    def truth(self, t: float) -> tuple[float, float, float, float, float]:
        x, y = self.at(t)
        return (float(x), float(y), self.vx, self.vy, self.radius)


def start_pose_for(pose_end: Pose2D, twist: Twist2D, duration_s: float) -> Pose2D:
    """The base pose ``duration_s`` before ``pose_end`` under a constant body ``twist``."""
    dx, dy, dth = arc_deltas(twist, np.array(-duration_s))
    return pose_end.compose(Pose2D(float(dx), float(dy), float(dth)))


def synth_scan(world: OccupancyGrid, stamp: float, pose_start: Pose2D, twist: Twist2D = ZERO_TWIST,
               circles: tuple[MovingCircle, ...] = (), n_beams: int = 720, period_s: float = 0.1,
               range_noise: float = 0.01, rng: np.random.Generator | None = None,
               mount: Pose2D | None = None, range_min: float = 0.15, range_max: float = 12.0) -> LaserScan:
    """One revolution starting at ``stamp`` with the base at ``pose_start``; no return = inf."""
    mount = Pose2D() if mount is None else mount
    angles = -math.pi + (np.arange(n_beams) + 0.5) * (2 * math.pi / n_beams)
    offsets = np.arange(n_beams) * (period_s / n_beams)
    dx, dy, dth = arc_deltas(twist, offsets)
    c, s = math.cos(pose_start.yaw), math.sin(pose_start.yaw)
    bx, by, byaw = pose_start.x + c * dx - s * dy, pose_start.y + s * dx + c * dy, pose_start.yaw + dth
    cb, sb = np.cos(byaw), np.sin(byaw)
    origin = np.stack([bx + cb * mount.x - sb * mount.y, by + sb * mount.x + cb * mount.y], axis=-1)
    world_angles = byaw + mount.yaw + angles
    r = raycast(world.distance, origin, world_angles, range_max)
    d = np.stack([np.cos(world_angles), np.sin(world_angles)], axis=-1)
    for circ in circles:
        oc = origin - circ.at(stamp + offsets)
        b = np.einsum("ij,ij->i", d, oc)
        disc = b * b - (np.einsum("ij,ij->i", oc, oc) - circ.radius ** 2)
        with np.errstate(invalid="ignore"):
            t_hit = -b - np.sqrt(disc)
        r = np.where((disc >= 0) & (t_hit > 0) & (t_hit < r), t_hit, r)
    if range_noise > 0:
        rng = np.random.default_rng(0) if rng is None else rng
        r = r * (1.0 + range_noise * rng.standard_normal(n_beams))
    r = np.where((r > range_max) | (r < range_min), np.inf, r)
    return LaserScan(stamp=stamp, angles=angles, ranges=r, time_offsets=offsets,
                     range_min=range_min, range_max=range_max, mount=mount)
