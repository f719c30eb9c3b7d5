"""The geometry of a simulated world: a static map, shapes absent from it, moving shapes.

One :class:`Scene` is what a beam can hit. The physics (:class:`robotnav.sim.world.World`) keeps
its truth in one, and scans synthesised from given poses (:mod:`robotnav.sim.synthetic_scans`, for
tests and benchmarks that need no physics) are cast against one, through the same compiled pass
(:meth:`robotnav.sim.raycast.RayCaster.scan`).

Builders for the usual pieces of a test or benchmark scene: :func:`room` (a walled rectangle,
optionally with boxes the robot's map knows), :func:`box` and :func:`post` (standing shapes),
:func:`walker` (a circle at constant velocity) and :func:`pacer` (a circle going back and forth).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from robotnav.core.types import Pose2D
from robotnav.maps.generate import Canvas
from robotnav.maps.grid import OccupancyGrid
from robotnav.sim.obstacles import Obstacle, ObstacleSet
from robotnav.sim.raycast import RayCaster

#: how long a :func:`walker` keeps going (it stands at the end of its path after that)
WALKER_DURATION_S = 3600.0


def room(width_m: float = 10.0, height_m: float = 8.0, resolution_m: float = 0.05,
         wall_m: float = 0.1, boxes: Sequence[tuple[float, float, float, float]] = (),
         origin_xy: tuple[float, float] = (0.0, 0.0), name: str = "room") -> OccupancyGrid:
    """A walled rectangle (lower-left corner at ``origin_xy``); ``boxes`` (cx, cy, sx, sy) in it."""
    c = Canvas(width_m, height_m, resolution_m, origin_xy).border(wall_m)
    for cx, cy, sx, sy in boxes:
        c.box(cx, cy, sx, sy)
    return c.grid(name=name)


def box(cx: float, cy: float, size_x_m: float, size_y_m: float, name: str = "") -> Obstacle:
    """A standing axis-aligned box, centre (cx, cy)."""
    return Obstacle("box", np.array([[cx, cy]]), half_x_m=size_x_m / 2, half_y_m=size_y_m / 2,
                    name=name)


def post(cx: float, cy: float, radius_m: float, name: str = "") -> Obstacle:
    """A standing circle (a person standing still, a pillar)."""
    return Obstacle("circle", np.array([[cx, cy]]), radius_m=radius_m, name=name)


def walker(x: float, y: float, vx: float, vy: float, radius_m: float,
           duration_s: float = WALKER_DURATION_S, name: str = "") -> Obstacle:
    """A circle at (x, y) at time 0 moving at constant (vx, vy) for ``duration_s``."""
    speed = math.hypot(vx, vy)
    if speed == 0.0:
        return post(x, y, radius_m, name)
    path = np.array([[x, y], [x + vx * duration_s, y + vy * duration_s]])
    return Obstacle("circle", path, radius_m=radius_m, speed_mps=speed, mode="once", name=name)


def pacer(a: tuple[float, float], b: tuple[float, float], speed_mps: float = 0.5,
          radius_m: float = 0.2, name: str = "") -> Obstacle:
    """A circle going back and forth between ``a`` and ``b`` at ``speed_mps`` (starting at ``a``)."""
    if speed_mps == 0.0 or tuple(a) == tuple(b):
        return post(a[0], a[1], radius_m, name)
    return Obstacle("circle", np.array([a, b], dtype=float), radius_m=radius_m,
                    speed_mps=speed_mps, mode="pingpong", name=name)


def rasterise(grid: OccupancyGrid, shapes: Sequence[Obstacle]) -> np.ndarray:
    """Cells of ``grid`` whose centre lies inside any of the (standing) shapes."""
    mask = np.zeros(grid.shape, dtype=bool)
    if not shapes:
        return mask
    iy, ix = np.indices(grid.shape)
    centres = grid.cell_to_world(ix, iy)
    px, py = centres[..., 0], centres[..., 1]
    for s in shapes:  # per shape, vectorised over cells
        cx, cy = s.position(0.0)
        if s.shape == "circle":
            mask |= np.hypot(px - cx, py - cy) <= s.radius_m
        else:
            mask |= (np.abs(px - cx) <= s.half_x_m) & (np.abs(py - cy) <= s.half_y_m)
    return mask


class Scene:
    """What a beam can hit: the static map, standing additions (rasterised into the world's own
    grid) and moving shapes (exact, at each beam's time).

    ``static_map`` is what the robot is given; ``grid`` is the world's occupancy (map + additions).
    """

    def __init__(self, static_map: OccupancyGrid, static_additions: Sequence[Obstacle] = (),
                 obstacles: Sequence[Obstacle] = ()) -> None:
        self.static_map = static_map
        self.additions = list(static_additions)
        self.obstacles = ObstacleSet(list(obstacles))
        occ = static_map.occupied | rasterise(static_map, self.additions)
        self.grid = static_map.with_occupied(occ) if self.additions else static_map
        self.caster = RayCaster.from_grid(self.grid)
        self.packed_obstacles = self.obstacles.packed()

    def ranges(self, history: np.ndarray, times, angles_laser, mount: Pose2D,
               max_range_m: float) -> np.ndarray:
        """True ranges of beams cast from a laser on a moving base, each at its own time.

        ``history``: (K, >= 4) rows t, x, y, yaw (unwrapped) of the base's pose, times increasing
        (interpolated linearly, held at the ends); ``times, angles_laser``: per beam; ``mount``:
        the laser in base_link. ``inf`` = nothing within ``max_range_m``.
        """
        return self.caster.scan(history, times, angles_laser, (mount.x, mount.y, mount.yaw),
                                max_range_m, self.packed_obstacles)
