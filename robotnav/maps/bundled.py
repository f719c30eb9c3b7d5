"""The bundled maps of ``config/maps/`` and how they are built (``tools/make_maps.py`` writes them).

Each map has a canonical task (start, goal) used by the benchmarks, the tests and the README:

``lab``
    The paper's experimental site (section VI): 8 m x 10 m at 0.05 m (160 x 200 cells), outer
    walls, three 0.3 m x 1 m blocks, and a wall across most of the room (y = 6 m, from x = 2.6 m
    to the east wall) that forces a detour through the gap at the west side.
    Task: (1.0, 1.0) -> (7.0, 9.0).
``paper_grid``
    In the spirit of the paper's Figs. 11, 12 and 15: 11 m x 11 m at 0.05 m with the map origin at
    (-0.5, -0.5), so the paper's start (1, 0) and goal (10, 10) are free cells 0.4 m inside the
    outer walls. A U-shaped pocket (open to the south, towards the start) sits across the straight
    line from start to goal, so a robot heading straight for the goal drives into it; a few
    scattered blocks as in Fig. 11.
    Task: (1.0, 0.0) -> (10.0, 10.0).
``maze``
    A perfect maze (one route between any two places) of 10 x 10 cells of 1 m (10 m x 10 m at
    0.05 m, seed 6), corridors 0.9 m wide: a 0.18 m robot with a 0.05 m margin keeps 0.44 m of
    free corridor. The route from the south-west to the north-east cell is about 50 m long.
    Task: centre of the south-west cell (0.5, 0.5) -> centre of the north-east cell (9.5, 9.5).
"""

from __future__ import annotations

import pathlib
from types import MappingProxyType
from typing import Callable

from robotnav.core import resources
from robotnav.maps.generate import Canvas, maze
from robotnav.maps.grid import OccupancyGrid

MAPS_DIR = resources.bundled("map")  # config/maps in a checkout, package data when installed
WALL_M = 0.1


def build_lab() -> OccupancyGrid:
    c = Canvas(8.0, 10.0, 0.05).border(WALL_M)
    c.rect(2.6, 5.9, 8.0, 6.1)      # the detour wall, attached to the east wall
    c.box(1.6, 3.4, 1.0, 0.3)       # block 1, across the way from the start to the gap
    c.box(4.2, 7.9, 0.3, 1.0)       # block 2, between the gap and the goal
    c.box(5.0, 3.0, 0.3, 1.0)       # block 3
    return c.grid(name="lab")


def build_paper_grid() -> OccupancyGrid:
    c = Canvas(11.0, 11.0, 0.05, origin_xy=(-0.5, -0.5)).border(WALL_M)
    # the U-shaped pocket, open towards the start (south-west): the straight line to the goal
    # enters it between the short west arm and the long east arm and meets its back, so a robot
    # heading straight for the goal ends in the north-east inner corner, 4.5 m deep; the way
    # out is back west, away from the goal
    c.rect(4.0, 7.5, 9.5, 7.8)      # its back, across the straight line to the goal
    c.rect(4.0, 5.5, 4.3, 7.8)      # short west arm
    c.rect(9.2, -0.5, 9.5, 7.8)     # long east arm, down to the south wall: no way round east
    # scattered static obstacles
    c.box(6.0, 1.5, 1.0, 0.6)
    c.box(1.5, 4.5, 0.6, 1.0)
    c.box(7.2, 3.0, 0.6, 0.6)
    c.box(5.5, 9.0, 1.0, 0.6)
    c.box(2.0, 8.8, 0.6, 0.6)
    return c.grid(name="paper_grid")


def build_maze() -> OccupancyGrid:
    g = maze(6, cells_x=10, cells_y=10, cell_m=1.0, resolution=0.05, wall_thickness_m=WALL_M)
    return OccupancyGrid(g.occupied, g.resolution, g.origin, name="maze")


BUILDERS: MappingProxyType[str, Callable[[], OccupancyGrid]] = MappingProxyType({
    "lab": build_lab,
    "paper_grid": build_paper_grid,
    "maze": build_maze,
})

TASKS: MappingProxyType[str, tuple[tuple[float, float], tuple[float, float]]] = MappingProxyType({
    "lab": ((1.0, 1.0), (7.0, 9.0)),
    "paper_grid": ((1.0, 0.0), (10.0, 10.0)),
    "maze": ((0.5, 0.5), (9.5, 9.5)),
})


def bundled_map_path(name: str) -> pathlib.Path:
    """``config/maps/NAME.yaml``."""
    if name not in BUILDERS:
        raise KeyError(f"no bundled map {name!r} (known: {', '.join(BUILDERS)})")
    return MAPS_DIR / f"{name}.yaml"
