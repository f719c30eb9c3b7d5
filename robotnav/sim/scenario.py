"""Scenario files (``config/scenarios/*.yaml``): the map, the task, and what the world adds.

The format is fixed (issue 5) so scenarios can be written by hand::

    map: ../maps/lab.yaml          # relative to this file
    start: [0.5, 0.5, 0.0]         # x, y (m), yaw (rad)
    goal: [9.0, 7.0]               # x, y (m), optional yaw (rad)
    time_limit_s: 120
    seed: 7
    static_additions:              # in the world, not in the map
      - {shape: box, center: [5.0, 5.0], size_m: [0.3, 1.0]}
    obstacles:                     # moving
      - {shape: circle, radius_m: 0.25, path: [[3.0, 1.0], [3.0, 6.0]], speed_mps: 0.4,
         mode: pingpong, start_delay_s: 0.0}

It is validated like the config files (:mod:`robotnav.core.configschema`): one line naming the file,
the key and what was expected. A start or goal whose footprint is not free in the world (the map
plus the static additions; the start also against the moving obstacles at t = 0) is such an error.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from typing import Literal

import numpy as np

from robotnav.core.configschema import Context, Invalid, load_section, param, read_yaml
from robotnav.core.errors import ConfigError, MapError
from robotnav.core.types import Pose2D
from robotnav.maps.grid import OccupancyGrid
from robotnav.maps.io import load_map
from robotnav.sim.obstacles import Obstacle

# What a scenario may hold: the simulator ray-casts every obstacle for every beam, and a moving
# obstacle's path is walked every physics step.
MAX_COORD_M = 1e4  # 10 km: beyond any map the loader accepts (2048 cells x 1 m)
MAX_STATIC_ADDITIONS = 500
MAX_OBSTACLES = 100
MAX_PATH_POINTS = 1000
MAX_TIME_S = 24 * 3600.0  # simulated time; a scenario's run stops at time_limit_s


@dataclasses.dataclass(frozen=True)
class StaticAddition:
    shape: Literal["box", "circle"]
    center: tuple[float, float] = param(ge=-MAX_COORD_M, le=MAX_COORD_M)
    size_m: tuple[float, float] | None = param(None, gt=0, le=1000.0)
    radius_m: float | None = param(None, gt=0, le=500.0)

    def check(self) -> None:
        _check_shape(self.shape, self.size_m, self.radius_m)

    def to_obstacle(self, name: str) -> Obstacle:
        return _shape(self.shape, self.size_m, self.radius_m, path=[self.center], name=name)


@dataclasses.dataclass(frozen=True)
class MovingObstacle:
    shape: Literal["box", "circle"]
    path: tuple[tuple[float, float], ...] = param(ge=-MAX_COORD_M, le=MAX_COORD_M, max_items=MAX_PATH_POINTS)
    speed_mps: float = param(ge=0, le=20.0)
    size_m: tuple[float, float] | None = param(None, gt=0, le=100.0)
    radius_m: float | None = param(None, gt=0, le=50.0)
    mode: Literal["pingpong", "loop", "once"] = "pingpong"
    start_delay_s: float = param(0.0, ge=0, le=MAX_TIME_S)

    def check(self) -> None:
        _check_shape(self.shape, self.size_m, self.radius_m)
        if len(self.path) == 0:
            raise Invalid("path", "a list of at least one [x, y] waypoint", "an empty list")

    def to_obstacle(self, name: str) -> Obstacle:
        return _shape(self.shape, self.size_m, self.radius_m, path=list(self.path), name=name,
                      speed_mps=self.speed_mps, mode=self.mode, start_delay_s=self.start_delay_s)


def _check_shape(shape, size_m, radius_m) -> None:
    if shape == "box":
        if size_m is None:
            raise Invalid("size_m", "[sx, sy] in metres for a box", "nothing (missing key)")
        if radius_m is not None:
            raise Invalid("radius_m", "no radius_m for a box (use size_m)", radius_m)
    else:
        if radius_m is None:
            raise Invalid("radius_m", "a radius in metres for a circle", "nothing (missing key)")
        if size_m is not None:
            raise Invalid("size_m", "no size_m for a circle (use radius_m)", list(size_m))


def _shape(shape, size_m, radius_m, **kw) -> Obstacle:
    if shape == "box":
        return Obstacle("box", half_x_m=size_m[0] / 2, half_y_m=size_m[1] / 2, **kw)
    return Obstacle("circle", radius_m=radius_m, **kw)


@dataclasses.dataclass(frozen=True)
class ScenarioFile:
    map: pathlib.Path
    start: tuple[float, float, float] = param(ge=-MAX_COORD_M, le=MAX_COORD_M)
    goal: tuple[float, ...] = param(ge=-MAX_COORD_M, le=MAX_COORD_M, max_items=3)
    time_limit_s: float = param(gt=0, le=MAX_TIME_S)
    seed: int = param(0, ge=0, le=2**32 - 1)
    static_additions: tuple[StaticAddition, ...] = param((), max_items=MAX_STATIC_ADDITIONS)
    obstacles: tuple[MovingObstacle, ...] = param((), max_items=MAX_OBSTACLES)

    def check(self) -> None:
        if len(self.goal) not in (2, 3):
            raise Invalid("goal", "a list of 2 or 3 numbers ([x, y] or [x, y, yaw])", list(self.goal))
        if len(self.goal) == 3 and not -math.pi <= self.goal[2] <= math.pi:
            raise Invalid("goal[2]", "a yaw in [-pi, pi] rad", self.goal[2])


@dataclasses.dataclass(frozen=True, eq=False)
class Scenario:
    """A loaded, checked scenario with its map and world contents."""

    name: str
    source: str
    map_path: pathlib.Path
    map: OccupancyGrid
    start: Pose2D
    goal_xy: tuple[float, float]
    goal_yaw: float | None
    time_limit_s: float
    seed: int
    static_additions: tuple[Obstacle, ...]
    obstacles: tuple[Obstacle, ...]


def load_scenario(path: str | pathlib.Path, footprint_radius_m: float,
                  unknown_is_occupied: bool = True) -> Scenario:
    """Read, validate and check a scenario; every problem is a one-line ConfigError or MapError."""
    src = str(path)
    data = read_yaml(path)
    spec: ScenarioFile = load_section(ScenarioFile, data, Context(path))
    if not spec.map.exists():
        raise ConfigError(src, "map", "an existing map file (relative to the scenario)",
                          repr(str(data.get("map"))))
    try:
        grid = load_map(spec.map, unknown_is_occupied=unknown_is_occupied)
    except MapError as e:
        raise ConfigError(src, "map", "a valid map_server map", str(e)) from None
    adds = tuple(a.to_obstacle(f"static_addition {i}") for i, a in enumerate(spec.static_additions))
    moving = tuple(o.to_obstacle(f"obstacle {i}") for i, o in enumerate(spec.obstacles))
    start = Pose2D(*spec.start)
    goal_xy = (spec.goal[0], spec.goal[1])
    _check_free(src, "start", grid, adds, moving, (start.x, start.y), footprint_radius_m)
    _check_free(src, "goal", grid, adds, (), goal_xy, footprint_radius_m)
    return Scenario(name=pathlib.Path(path).stem, source=src, map_path=spec.map, map=grid,
                    start=start, goal_xy=goal_xy,
                    goal_yaw=spec.goal[2] if len(spec.goal) == 3 else None,
                    time_limit_s=spec.time_limit_s, seed=spec.seed,
                    static_additions=adds, obstacles=moving)


def _check_free(src, key, grid: OccupancyGrid, adds, moving, xy, radius) -> None:
    x, y = xy
    if not bool(grid.contains((x, y))):
        raise ConfigError(src, key, f"a point inside the map ({_extent(grid)})", f"({x:g}, {y:g})")
    # distance to the nearest blocked cell's edge, as the world measures it
    d = float(grid.distance.distance_at(np.array((x, y)))) - 0.5 * grid.resolution
    what = "the map"
    for o in list(adds) + list(moving):
        od = o.signed_distance(x, y, 0.0)
        if od < d:
            d, what = od, o.name
    if d < radius:
        raise ConfigError(src, key, f"a position where the {radius:g} m footprint is free",
                          f"({x:g}, {y:g}), {max(d, 0.0):.3f} m from {what}")


def _extent(grid: OccupancyGrid) -> str:
    o = grid.origin
    return f"x {o.x:g}..{o.x + grid.width_m:g}, y {o.y:g}..{o.y + grid.height_m:g}"
