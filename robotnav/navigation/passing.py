"""Passing people head-on: keep to one side of the path, slow down, pull over if need be.

In a narrow corridor DWA alone treats an oncoming walker as something to get away from: every
candidate that keeps to the path meets the walker's prediction, and the ones left are those that
back off, so the robot retreats for metres in front of someone who would simply have walked past.
People keep to one side and slow down; so does this.

Each cycle, :meth:`PassingPolicy.adjust` looks at the tracked moving obstacles ``(x, y, vx, vy,
radius)`` in the path's frame at the robot (``u`` along the path, ``n`` to its left):

- **Oncoming**: ahead along the path (0 < along <= ``lookahead_m``) and coming towards the robot
  (its speed along the path <= ``-min_speed_mps``) more than it moves across.
- **In conflict**: its lateral offset from the path line is less than the sum of the two radii
  and ``gap_m``: driving the path would pass it closer than ``gap_m``.

For the nearest oncoming obstacle in conflict, the robot takes the side away from it (the right,
``n`` negative, when it walks on the path line or to its left: keep right), at the lateral offset
that leaves ``gap_m`` to it, but no farther out than the static map allows: every point of that
line over the stretch ahead must keep ``wall_clearance_m`` beyond the footprint (the map's
clearance field). The local goal moves to that offset ``goal_ahead_m`` along the path, so DWA
strafes over while it drives on, and the speed is capped at ``speed_mps`` until the obstacle is
past. When the room to that side is too small to leave ``gap_m``, the robot pulls over as far as
the room goes and waits there (speed cap ``wait_speed_mps``) for the obstacle to pass: a robot
out of the walker's lane is not run into, a robot backing away down the corridor is in it the
whole time.

People are not always tracked (one walking close along a wall may look like part of it), so in
a passage narrower than ``narrow_width_m`` the robot keeps to the right of its path anyway, as
far as the room allows (at most ``keep_right_max_m``): whoever comes the other way finds their
half of the corridor free. Otherwise the local goal and speed cap are returned unchanged.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence

import numpy as np

from robotnav.maps.grid import DistanceField
from robotnav.navigation import _room_kernel
from robotnav.navigation.params import PassingParams


@dataclasses.dataclass(frozen=True)
class PassingDecision:
    local_goal: np.ndarray
    speed_limit_mps: float
    passing: bool = False
    offset_m: float = 0.0   # lateral offset of the local goal from the path (left positive)
    room_ok: bool = True     # the side has room to leave gap_m


class PassingPolicy:
    def __init__(self, params: PassingParams, footprint_radius_m: float) -> None:
        self.p = params
        self.footprint_radius_m = float(footprint_radius_m)
        self._field: Any = None
        self._offs = np.zeros(0)
        self._offs_key: tuple[float, float] | None = None
        self._arcs = np.zeros(0)
        self._arcs_key: tuple[float, float, float] | None = None
        _room_kernel.warm_up()  # compiled once per machine (``robotnav warmup``), loaded after

    def adjust(self, xy: np.ndarray, selector: Any, local_goal: np.ndarray, speed_limit_mps: float,
               moving_obstacles: Sequence[tuple], static_field: Any) -> PassingDecision:
        """The local goal and speed cap, kept or shifted to one side for an oncoming obstacle.

        ``selector``: the path's :class:`~robotnav.navigation.local_goal.LocalGoalSelector`
        (already updated this cycle); ``static_field``: clearance field with ``distance_at``."""
        self._field = static_field
        p = self.p
        keep = PassingDecision(local_goal, speed_limit_mps)
        if not p.enabled:
            return keep
        s0 = selector.progress_m()
        # every path point this cycle may read, in one lookup (see _arcs)
        pts = selector.points_at(s0 + self._arcs_ahead())
        a, b = pts[0], pts[1]
        u = b - a
        norm = math.hypot(u[0], u[1])
        if norm < 1e-6:
            return keep
        u = u / norm
        n = np.array([-u[1], u[0]])
        if not len(moving_obstacles):
            return self._keep_right(selector, s0, n, keep, pts)
        obs = np.asarray(moving_obstacles, dtype=float).reshape(-1, 5)
        rel = obs[:, :2] - xy
        along = rel @ u
        lat = (obs[:, :2] - a) @ n
        v_along = obs[:, 2:4] @ u
        v_lat = obs[:, 2:4] @ n
        reach = obs[:, 4] + self.footprint_radius_m + p.gap_m
        # oncoming and in conflict, of a handful of rows: compared as floats, not a dozen ufunc calls
        al, la, va, vl, re = along.tolist(), lat.tolist(), v_along.tolist(), v_lat.tolist(), reach.tolist()
        conflict = [j for j in range(len(al)) if 0 < al[j] <= p.lookahead_m and va[j] <= -p.min_speed_mps
                    and abs(vl[j]) < abs(va[j]) and abs(la[j]) < re[j]]
        if not conflict:
            return self._keep_right(selector, s0, n, keep, pts)
        i = min(conflict, key=al.__getitem__)  # the nearest along the path (the first of equals)
        side = 1.0 if la[i] < -0.05 else -1.0  # away from it; keep right when it is central or left
        want = la[i] + side * re[i]            # signed lateral offset that leaves gap_m
        room = self._room(selector, s0, min(al[i], p.lookahead_m), n, side, static_field)
        offset = side * min(abs(want), room)  # |lat| < reach: want lies on `side`
        room_ok = abs(want) <= room + 1e-9
        goal = pts[3] + n * offset  # the path point goal_ahead_m ahead
        cap = min(speed_limit_mps, p.speed_mps if room_ok else p.wait_speed_mps)
        return PassingDecision(goal, cap, passing=True, offset_m=float(offset), room_ok=room_ok)

    def _keep_right(self, selector: Any, s0: float, n: np.ndarray, keep: PassingDecision,
                    pts: np.ndarray) -> PassingDecision:
        """In a passage narrower than ``narrow_width_m`` over the next ``narrow_probe_m`` of
        path, the local goal keeps to the right of the path by as much as the room allows (at most
        ``keep_right_max_m``): whoever comes the other way (tracked or not) finds its half free.
        ``pts``: the path points at ``s0 +`` :meth:`_arcs_ahead`."""
        p = self.p
        if p.narrow_width_m <= 0 or self._field is None:
            return keep
        base = pts[4:]  # _stations(selector, s0, narrow_probe_m): the same stations for both sides
        f = self._field
        if getattr(type(f), "distance_at", None) is DistanceField.distance_at:  # both sides in one call
            o = f.origin
            h, w = f.values.shape
            right, left = _room_kernel.room_both_sides(base, float(n[0]), float(n[1]), self._offsets(), f.padded,
                                                       o.x, o.y, o.yaw, f.resolution, w, h,
                                                       self.footprint_radius_m + p.wall_clearance_m)
        else:
            right = self._room(selector, s0, p.narrow_probe_m, n, -1.0, f, base)
            left = self._room(selector, s0, p.narrow_probe_m, n, 1.0, f, base)
        width = left + right + 2.0 * (self.footprint_radius_m + p.wall_clearance_m)
        if width >= p.narrow_width_m or right <= 0.0:
            return keep
        offset = -min(right, p.keep_right_max_m)
        goal = pts[2] + n * offset  # the path point narrow_goal_ahead_m ahead
        return PassingDecision(goal, keep.speed_limit_mps, passing=False, offset_m=float(offset))

    def _offsets(self) -> np.ndarray:
        """The lateral offsets probed, 0 to ``max_offset_m`` by ``probe_step_m`` (made once)."""
        p = self.p
        key = (p.max_offset_m, p.probe_step_m)
        if self._offs_key != key:
            self._offs = np.arange(0.0, p.max_offset_m + 1e-9, p.probe_step_m)
            self._offs_key = key
        return self._offs

    def _arcs_ahead(self) -> np.ndarray:
        """The arc lengths, from the robot's progress, of every path point :meth:`adjust` may
        read: the path's direction (0 and 0.5 m), the goals shifted ``narrow_goal_ahead_m`` and
        ``goal_ahead_m`` ahead, then :meth:`_keep_right`'s stations (made once: the lookup of each
        point is the same in one call as in several)."""
        p = self.p
        key = (p.narrow_goal_ahead_m, p.goal_ahead_m, p.narrow_probe_m)
        if self._arcs_key != key:
            self._arcs = np.concatenate([[0.0, 0.5, p.narrow_goal_ahead_m, p.goal_ahead_m],
                                         _station_arcs(p.narrow_probe_m)])
            self._arcs_key = key
        return self._arcs

    @staticmethod
    def _stations(selector: Any, s0: float, ahead_m: float) -> np.ndarray:
        """The path points probed by :meth:`_room`: every 0.25 m over the next ``ahead_m``."""
        return selector.points_at(s0 + _station_arcs(ahead_m))

    def _room(self, selector: Any, s0: float, ahead_m: float, n: np.ndarray, side: float,
              static_field: Any, base: np.ndarray | None = None) -> float:
        """How far (m) to ``side`` of the path the footprint keeps ``wall_clearance_m`` from the
        static map over the next ``ahead_m`` of path (the smallest over the stretch); ``base``:
        :meth:`_stations` of these arguments, if already made."""
        p = self.p
        if static_field is None:
            return p.max_offset_m
        if base is None:
            base = self._stations(selector, s0, ahead_m)                # (S, 2)
        offs = self._offsets()                                         # (L,)
        threshold = self.footprint_radius_m + p.wall_clearance_m
        if getattr(type(static_field), "distance_at", None) is DistanceField.distance_at:
            # compiled: each station walked outwards to its first blocked offset (the same answer)
            o = static_field.origin
            h, w = static_field.values.shape
            first = _room_kernel.first_blocked(base, float(n[0]), float(n[1]), float(side), offs,
                                               static_field.padded, o.x, o.y, o.yaw,
                                               static_field.resolution, w, h, threshold)
            return 0.0 if first == 0 else float(offs[first - 1])
        pts = base[:, None, :] + side * offs[None, :, None] * n         # (S, L, 2)
        free = static_field.distance_at(pts.reshape(-1, 2)).reshape(len(base), len(offs)) >= threshold
        # contiguous from the path outwards: the first blocked offset ends the room on that probe
        blocked = ~free
        first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), len(offs))
        last_free = first - 1
        if (last_free < 0).any():
            return 0.0
        return float(offs[int(last_free.min())])


def _station_arcs(ahead_m: float) -> np.ndarray:
    """The arc lengths of the stations from the robot's progress: every 0.25 m over ``ahead_m``."""
    return np.arange(0.0, max(ahead_m, 0.0) + 1e-9, 0.25)
