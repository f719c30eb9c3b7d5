"""Occupancy grids and their distance fields.

Layout follows ROS map_server: ``origin`` is the pose of the lower-left corner of cell (0, 0);
arrays are indexed ``[iy, ix]`` with ``iy = 0`` the bottom row (y up) and ``ix = 0`` the left
column (x right). A cell's centre is at ``origin + ((ix + 0.5) * res, (iy + 0.5) * res)``.
"""

from __future__ import annotations

import dataclasses
import math
from functools import cached_property

import numpy as np
from scipy import ndimage

from robotnav.core.types import Pose2D


class DistanceField:
    """Metres from every cell centre to the nearest blocked cell centre, with lookup at points.

    Blocked cells are 0; points outside the map read 0 (outside is treated as blocked).
    """

    def __init__(self, values: np.ndarray, resolution: float, origin: Pose2D) -> None:
        self.values = values
        self.resolution = float(resolution)
        self.origin = origin
        # np.pad(values, 1) without its argument handling (a costmap makes one field per rebuild)
        padded = np.zeros(tuple(n + 2 for n in values.shape), dtype=values.dtype)
        padded[(slice(1, -1),) * values.ndim] = values
        self._padded = padded

    @property
    def padded(self) -> np.ndarray:
        """The values with one cell of zeros around them (what :meth:`distance_at` reads)."""
        return self._padded

    def distance_at(self, xy: np.ndarray) -> np.ndarray:
        """Bilinear distance (m) at points ``xy[..., 2]`` in the map frame."""
        xy = np.asarray(xy, dtype=float)
        fx, fy = _to_cell_float(xy, self.origin, self.resolution)
        # padded array: cell (ix, iy) centre sits at padded float coordinate (ix + 1, iy + 1)
        gx = np.clip(fx - 0.5 + 1.0, 0.0, self._padded.shape[1] - 1.000001)
        gy = np.clip(fy - 0.5 + 1.0, 0.0, self._padded.shape[0] - 1.000001)
        x0 = gx.astype(np.intp)
        y0 = gy.astype(np.intp)
        tx = gx - x0
        ty = gy - y0
        p = self._padded
        v = (p[y0, x0] * (1 - tx) * (1 - ty) + p[y0, x0 + 1] * tx * (1 - ty)
             + p[y0 + 1, x0] * (1 - tx) * ty + p[y0 + 1, x0 + 1] * tx * ty)
        h, w = self.values.shape
        outside = (fx < 0) | (fy < 0) | (fx >= w) | (fy >= h)
        return np.where(outside, 0.0, v)

    def gradient(self) -> tuple[np.ndarray, np.ndarray]:
        """d(distance)/dx and d(distance)/dy per cell (1/m units: metres per metre)."""
        gy, gx = np.gradient(self.values, self.resolution)
        return gx, gy


def _to_cell_float(xy: np.ndarray, origin: Pose2D, res: float) -> tuple[np.ndarray, np.ndarray]:
    dx = xy[..., 0] - origin.x
    dy = xy[..., 1] - origin.y
    if origin.yaw != 0.0:
        c, s = math.cos(origin.yaw), math.sin(origin.yaw)
        dx, dy = c * dx + s * dy, -s * dx + c * dy
    return dx / res, dy / res


@dataclasses.dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A static map: ``occupied`` and ``unknown`` boolean arrays ``[iy, ix]`` (row 0 at the bottom)."""

    occupied: np.ndarray
    resolution: float
    origin: Pose2D = dataclasses.field(default_factory=Pose2D)
    unknown: np.ndarray | None = None
    unknown_is_occupied: bool = True
    name: str = ""

    def __post_init__(self) -> None:
        occ = np.array(self.occupied, dtype=bool)
        occ.setflags(write=False)
        object.__setattr__(self, "occupied", occ)
        unk = np.zeros_like(occ) if self.unknown is None else np.array(self.unknown, dtype=bool)
        if unk.shape != occ.shape:
            raise ValueError("unknown mask must match the occupancy shape")
        unk.setflags(write=False)
        object.__setattr__(self, "unknown", unk)
        if not (self.resolution > 0 and math.isfinite(self.resolution)):
            raise ValueError(f"resolution must be > 0, got {self.resolution}")
        if occ.ndim != 2 or occ.size == 0:
            raise ValueError("occupancy must be a non-empty 2-D array")

    # geometry ------------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape  # (rows = ny, cols = nx)

    @property
    def width_m(self) -> float:
        return self.shape[1] * self.resolution

    @property
    def height_m(self) -> float:
        return self.shape[0] * self.resolution

    def world_to_cell(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cell indices (ix, iy) containing points ``xy[..., 2]`` (may be out of bounds)."""
        fx, fy = _to_cell_float(np.asarray(xy, dtype=float), self.origin, self.resolution)
        return np.floor(fx).astype(np.intp), np.floor(fy).astype(np.intp)

    def cell_to_world(self, ix, iy) -> np.ndarray:
        """Centres of cells (ix, iy) as ``[..., 2]`` points in the map frame."""
        lx = (np.asarray(ix, dtype=float) + 0.5) * self.resolution
        ly = (np.asarray(iy, dtype=float) + 0.5) * self.resolution
        c, s = math.cos(self.origin.yaw), math.sin(self.origin.yaw)
        return np.stack([self.origin.x + c * lx - s * ly, self.origin.y + s * lx + c * ly], axis=-1)

    def in_bounds(self, ix, iy) -> np.ndarray:
        ix, iy = np.asarray(ix), np.asarray(iy)
        return (ix >= 0) & (iy >= 0) & (ix < self.shape[1]) & (iy < self.shape[0])

    def contains(self, xy) -> np.ndarray:
        ix, iy = self.world_to_cell(np.asarray(xy, dtype=float))
        return self.in_bounds(ix, iy)

    # obstacles -----------------------------------------------------------------------------
    @cached_property
    def blocked(self) -> np.ndarray:
        """Cells the robot may not enter: occupied, and unknown unless switched off."""
        b = self.occupied | self.unknown if self.unknown_is_occupied else self.occupied.copy()
        b.setflags(write=False)
        return b

    @cached_property
    def distance(self) -> DistanceField:
        """The clearance field: metres from each cell centre to the nearest blocked cell."""
        if not self.blocked.any():
            values = np.full(self.shape, np.hypot(*self.shape) * self.resolution)
        else:
            values = ndimage.distance_transform_edt(~self.blocked) * self.resolution
        values.setflags(write=False)
        return DistanceField(values, self.resolution, self.origin)

    def inflated(self, radius_m: float) -> np.ndarray:
        """Cells whose centre lies within ``radius_m`` of a blocked cell centre (blocked included)."""
        return self.distance.values <= radius_m

    def is_free(self, xy, radius_m: float = 0.0) -> np.ndarray:
        """Points inside the map whose clearance exceeds ``radius_m``."""
        xy = np.asarray(xy, dtype=float)
        ix, iy = self.world_to_cell(xy)
        inside = self.in_bounds(ix, iy)
        ixc = np.clip(ix, 0, self.shape[1] - 1)
        iyc = np.clip(iy, 0, self.shape[0] - 1)
        return inside & (self.distance.values[iyc, ixc] > radius_m)

    def with_occupied(self, occupied: np.ndarray) -> OccupancyGrid:
        """The same grid geometry with another occupancy array (costmaps, world additions)."""
        return dataclasses.replace(self, occupied=occupied)
