"""Global planning: traditional A*, the paper's improved A*, key points, Bézier smoothing, metrics.

One interface for every planner::

    planner = make_planner("improved", grid, params, inflation_radius_m)
    result = planner.plan(start_xy, goal_xy, dynamic_obstacles=())  # OutsideMap, StartOccupied,
    result.path, result.raw_points, result.metrics, result.expanded_nodes  # GoalOccupied, NoPath

``make_planner`` prepares the grid once (one distance transform and an integral image: a few ms
on 160 x 200), so the navigator can build a planner for every new costmap. This package's
``__init__`` stays light (the config imports ``planning.params``): the planners and their
compiled loops are imported when a planner is made.
"""

from __future__ import annotations

import importlib
from types import MappingProxyType

PLANNERS = MappingProxyType({
    "astar": "robotnav.planning.astar:AStarPlanner",
    "improved": "robotnav.planning.improved:ImprovedAStarPlanner",
})


def make_planner(name: str, grid, params=None, inflation_radius_m: float = 0.0, **kwargs):
    """A planner by name ("astar" or "improved") for ``grid`` (an OccupancyGrid or PlanningGrid).

    ``params`` is a :class:`PlannerParams` (defaults when None). Extra keyword arguments go to the
    planner (``smooth=False`` for the improved planner).
    """
    from robotnav.planning.params import PlannerParams

    target = PLANNERS.get(name)
    if target is None:
        raise ValueError(f"unknown planner {name!r} (known: {', '.join(PLANNERS)})")
    module, _, cls = target.partition(":")
    planner_cls = getattr(importlib.import_module(module), cls)
    return planner_cls(grid, params if params is not None else PlannerParams(),
                       float(inflation_radius_m), **kwargs)


def inflation_radius_m(config) -> float:
    """The planners' inflation radius for a RobotConfig: footprint radius + map.inflation_margin_m."""
    return config.map.inflation_radius_m(config.geometry.footprint_radius_m)


def warm_up() -> None:
    """Compile (first run on a machine) or load (cached) the planners' loops on a tiny map.

    Call once at start-up, so that the first real plan is not charged the numba load time
    (about 0.2-0.4 s from the cache; several seconds on the very first run).
    """
    import numpy as np

    from robotnav.maps.grid import OccupancyGrid

    occ = np.zeros((20, 20), dtype=bool)
    occ[10, :12] = True
    grid = OccupancyGrid(occ, 0.05)
    for name in PLANNERS:
        make_planner(name, grid, None, 0.05).plan((0.2, 0.2), (0.3, 0.8), dynamic_obstacles=[(0.5, 0.3, 0.05)])
