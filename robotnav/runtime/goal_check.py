"""Goals refused before the robot moves: outside the map, in (or closer than the inflation radius
to) an obstacle, or with no free connection to the robot. The planner's free cells are labelled
into 8-connected components once, so each check is a lookup (``robotnav serve``, ``robotnav run``).
"""

from __future__ import annotations

import numpy as np

from robotnav.core.errors import NoPath, OutsideMap, PlanningError, StartOccupied


class GoalCheck:
    """Refuse a goal before the robot moves: outside the map, in (or too close to) an obstacle,
    or with no free connection to the robot (8-connected components of the planner's free cells,
    labelled once: each check is a lookup)."""

    def __init__(self, grid, inflation_radius_m: float) -> None:
        from scipy import ndimage

        from robotnav.planning.prepared import PlanningGrid

        self.grid = grid
        self.pg = PlanningGrid(grid, inflation_radius_m)
        self.labels, _ = ndimage.label(self.pg.free, structure=np.ones((3, 3), dtype=int))

    def _component(self, xy, what: str) -> int:
        ix, iy = self.pg.attach(xy, what)
        return int(self.labels[iy, ix])

    def check_goal(self, xy: tuple[float, float], robot_xy: tuple[float, float] | None) -> None:
        """Raises OutsideMap / GoalOccupied (bad input) or NoPath."""
        goal_c = self._component(xy, "goal")
        if robot_xy is None:
            return
        try:
            start_c = self._component(robot_xy, "start")
        except StartOccupied:
            return  # the robot stands in the inflation zone: the planner's recovery will tell
        except OutsideMap:
            return
        if start_c != goal_c:
            raise NoPath(f"goal ({xy[0]:g}, {xy[1]:g}) is not reachable from the robot at "
                         f"({robot_xy[0]:.2f}, {robot_xy[1]:.2f}): no free connection on the map")

    def check_pose(self, xy: tuple[float, float]) -> None:
        """A pose the robot can stand at: inside the map, not in an occupied cell."""
        if not bool(self.grid.contains(xy)):
            raise OutsideMap(f"pose ({xy[0]:g}, {xy[1]:g}) is outside the map ({self.pg.extent_text()})")
        if not bool(self.grid.is_free(xy)):
            raise StartOccupied(f"pose ({xy[0]:g}, {xy[1]:g}) is inside an obstacle")

    def refuse(self, what: str, xy: tuple[float, float], robot_xy: tuple[float, float] | None) -> None:
        """:meth:`check_goal` with ``what`` in front of the reason (the typed error's exit status)."""
        try:
            self.check_goal(xy, robot_xy)
        except PlanningError as e:
            raise type(e)(f"{what}: {e}") from None
