"""Small doubles for the navigator's unit tests: a room grid, a recording planner and controller,
a point robot that follows the commanded twist, and a Navigator built from them."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from robotnav.core.types import Path, Pose2D, Twist2D, wrap_angle
from robotnav.maps.grid import OccupancyGrid
from robotnav.navigation.modes import MODES
from robotnav.navigation.navigator import Navigator
from robotnav.navigation.params import NavigationParams
from robotnav.navigation.types import WorldView

RES = 0.05
LIMITS = SimpleNamespace(max_vx_mps=0.5, min_vx_mps=-0.2, max_wz_radps=1.5, max_ax_mps2=1.0,
                         max_ay_mps2=1.0)
FOOTPRINT_M = 0.2


def room(width_m: float = 6.0, height_m: float = 4.0, boxes=()) -> OccupancyGrid:
    """A walled room; ``boxes`` are (x0, y0, x1, y1) in metres, occupied."""
    nx, ny = round(width_m / RES), round(height_m / RES)
    occ = np.zeros((ny, nx), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    for x0, y0, x1, y1 in boxes:
        occ[round(y0 / RES):round(y1 / RES), round(x0 / RES):round(x1 / RES)] = True
    return OccupancyGrid(occ, RES)


class FakePlanner:
    """plan_fn: a straight path from start to goal; records every call; raises ``fail`` if set."""

    def __init__(self, fail: Exception | None = None) -> None:
        self.calls: list[SimpleNamespace] = []
        self.fail = fail

    def __call__(self, grid, start, goal, dynamic_obstacles):
        self.calls.append(SimpleNamespace(grid=grid, start=start, goal=goal, dyn=dynamic_obstacles))
        if self.fail is not None:
            raise self.fail
        n = max(int(math.hypot(goal[0] - start[0], goal[1] - start[1]) / 0.05), 2)
        return SimpleNamespace(path=Path(np.linspace(start, goal, n), key_points=[start, goal]))


CRUISE = Twist2D(0.3, 0.0, 0.0)


class FakeController:
    """The DWA's interface: answers a fixed twist (or no admissible command) and records calls."""

    def __init__(self, twist: Twist2D = CRUISE, ok: bool = True, reason: str = "ok") -> None:
        self.twist, self.ok, self.reason = twist, ok, reason
        self.calls: list[SimpleNamespace] = []

    def compute(self, pose, velocity, local_goal, *, static_field, scan_points_xy, dynamic_obstacles,
                speed_limit_mps):
        self.calls.append(SimpleNamespace(pose=pose, local_goal=np.array(local_goal, dtype=float),
                                          dyn=dynamic_obstacles, speed_limit=speed_limit_mps))
        return SimpleNamespace(ok=self.ok, twist=self.twist if self.ok else Twist2D(), reason=self.reason)


class SyncWorker:
    """The plan worker's interface, planning at once on the caller's thread; the outcome is due
    ``latency_s`` after the request (as :class:`PlanWorker` does in deterministic mode)."""

    def __init__(self, plan_fn, latency_s: float) -> None:
        self.plan_fn, self.latency_s = plan_fn, latency_s
        self._pending = None
        self.closed = False

    @property
    def busy(self) -> bool:
        return self._pending is not None

    def submit_plan(self, now, grid, start, goal, dynamic_obstacles, tag=None) -> bool:
        if self._pending is not None:
            return False
        try:
            out = self.plan_fn(grid, start, goal, dynamic_obstacles)
        except Exception as e:
            out = e
        self._pending = (now, out, tag)
        return True

    def poll(self, now):
        if self._pending is None or now < self._pending[0] + self.latency_s:
            return None
        _, out, tag = self._pending
        self._pending = None
        return out, tag

    def close(self) -> None:
        self.closed = True


def params(**kw) -> NavigationParams:
    kw.setdefault("plan_in_process", False)  # a thread worker, deterministic latency
    return NavigationParams(**kw)


def navigator(mode: str = "hybrid", grid: OccupancyGrid | None = None, plan_fn=None, controller=None,
              holonomic: bool = True, **kw) -> Navigator:
    p = params(mode=mode, **kw)
    strategy = MODES[mode](p, controller=controller or FakeController(), limits=LIMITS,
                           holonomic=holonomic, footprint_radius_m=FOOTPRINT_M)
    plan_fn = plan_fn if plan_fn is not None else FakePlanner()
    return Navigator(p, mode=strategy, plan_fn=plan_fn, static_grid=grid if grid is not None else room(),
                     limits=LIMITS, footprint_radius_m=FOOTPRINT_M, holonomic=holonomic, deterministic=True,
                     worker=SyncWorker(plan_fn, p.plan_latency_s))


def move(pose: Pose2D, tw: Twist2D, dt: float) -> Pose2D:
    """A point robot that does exactly what it is told (body-frame twist, Euler step)."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    return Pose2D(pose.x + (c * tw.vx - s * tw.vy) * dt, pose.y + (s * tw.vx + c * tw.vy) * dt,
                  wrap_angle(pose.yaw + tw.wz * dt))


def view_of(grid: OccupancyGrid, moving=(), costmap: OccupancyGrid | None = None) -> WorldView:
    """The world as perception would hand it: the static field, and a costmap (default: the grid)."""
    cm = costmap if costmap is not None else grid
    return WorldView(grid.distance, lambda: cm, lambda: cm.distance, None, list(moving))
