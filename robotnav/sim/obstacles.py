"""Obstacles of the simulated world: boxes and circles, standing or moving along waypoints.

A moving obstacle travels its waypoints at ``speed_mps`` after ``start_delay_s``: ``once`` stops at
the last waypoint, ``loop`` returns from the last to the first and goes round again, ``pingpong``
goes back and forth. Positions are a pure function of time, so the world never integrates them
and every query (a physics step, every beam of a skewed scan) is exact and deterministic.
Boxes are axis-aligned.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np

from robotnav.sim.raycast import PackedShapes, ray_boxes, ray_circles


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A circle (``radius_m``) or an axis-aligned box (``half_x_m``, ``half_y_m``)."""

    shape: str  # "circle" | "box"
    path: np.ndarray  # (K, 2) waypoints; one point = standing still
    radius_m: float = 0.0
    half_x_m: float = 0.0
    half_y_m: float = 0.0
    speed_mps: float = 0.0
    mode: str = "once"  # once | loop | pingpong
    start_delay_s: float = 0.0
    name: str = ""
    _cum: list = field(default_factory=list, init=False, repr=False)
    _xs: list = field(default_factory=list, init=False, repr=False)
    _ys: list = field(default_factory=list, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.shape not in ("circle", "box"):
            raise ValueError(f"unknown obstacle shape {self.shape!r}")
        if self.mode not in ("once", "loop", "pingpong"):
            raise ValueError(f"unknown obstacle mode {self.mode!r}")
        pts = np.array(self.path, dtype=float).reshape(-1, 2)
        if pts.shape[0] == 0:
            raise ValueError("an obstacle needs at least one point")
        if self.mode == "loop" and pts.shape[0] > 1:
            pts = np.vstack([pts, pts[:1]])
        pts.setflags(write=False)
        object.__setattr__(self, "path", pts)
        seg = np.hypot(*np.diff(pts, axis=0).T) if pts.shape[0] > 1 else np.zeros(0)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        self._cum.extend(cum.tolist())
        self._xs.extend(pts[:, 0].tolist())
        self._ys.extend(pts[:, 1].tolist())

    @property
    def length_m(self) -> float:
        return self._cum[-1]

    @property
    def extent_m(self) -> float:
        """Radius of the smallest circle around the centre that holds the shape."""
        return self.radius_m if self.shape == "circle" else math.hypot(self.half_x_m, self.half_y_m)

    def _arc(self, t: float) -> float:
        s = self.speed_mps * max(0.0, t - self.start_delay_s)
        L = self._cum[-1]
        if L <= 0.0:
            return 0.0
        if self.mode == "once":
            return min(s, L)
        if self.mode == "loop":
            return math.fmod(s, L)
        u = math.fmod(s, 2.0 * L)
        return L - abs(u - L)

    def position(self, t: float) -> tuple[float, float]:
        """Centre at time ``t`` (scalar, allocation-free: the physics calls it every step)."""
        cum = self._cum
        if len(cum) == 1:
            return self._xs[0], self._ys[0]
        s = self._arc(t)
        i = min(max(bisect.bisect_right(cum, s) - 1, 0), len(cum) - 2)
        seg = cum[i + 1] - cum[i]
        f = 0.0 if seg <= 0.0 else (s - cum[i]) / seg
        return (self._xs[i] + f * (self._xs[i + 1] - self._xs[i]),
                self._ys[i] + f * (self._ys[i + 1] - self._ys[i]))

    def positions(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centres at many times (vectorised): two arrays shaped like ``times``."""
        times = np.asarray(times, dtype=float)
        cum = np.asarray(self._cum)
        if cum.size == 1:
            return np.full(times.shape, self._xs[0]), np.full(times.shape, self._ys[0])
        s = self.speed_mps * np.maximum(0.0, times - self.start_delay_s)
        L = cum[-1]
        if L <= 0.0:
            s = np.zeros_like(s)
        elif self.mode == "once":
            s = np.minimum(s, L)
        elif self.mode == "loop":
            s = np.fmod(s, L)
        else:
            s = L - np.abs(np.fmod(s, 2.0 * L) - L)
        return np.interp(s, cum, self._xs), np.interp(s, cum, self._ys)

    def velocity(self, t: float, h: float = 1e-3) -> tuple[float, float]:
        """Centre velocity (m/s) by a central difference."""
        x0, y0 = self.position(t - h)
        x1, y1 = self.position(t + h)
        return (x1 - x0) / (2 * h), (y1 - y0) / (2 * h)

    def signed_distance(self, px: float, py: float, t: float) -> float:
        """Distance (m) from a point to the shape's edge at time ``t`` (negative inside)."""
        cx, cy = self.position(t)
        if self.shape == "circle":
            return math.hypot(px - cx, py - cy) - self.radius_m
        qx = abs(px - cx) - self.half_x_m
        qy = abs(py - cy) - self.half_y_m
        outside = math.hypot(max(qx, 0.0), max(qy, 0.0))
        return outside + min(max(qx, qy), 0.0)


_MODES = {"once": 0, "loop": 1, "pingpong": 2}


class ObstacleSet:
    """The world's obstacles, with ray intersections vectorised over beams x obstacles."""

    def __init__(self, obstacles: list[Obstacle]) -> None:
        self.obstacles = list(obstacles)
        self._circles = [o for o in self.obstacles if o.shape == "circle"]
        self._boxes = [o for o in self.obstacles if o.shape == "box"]
        self._radius = np.array([o.radius_m for o in self._circles])
        self._hx = np.array([o.half_x_m for o in self._boxes])
        self._hy = np.array([o.half_y_m for o in self._boxes])
        self._packed: PackedShapes | None = None

    def __len__(self) -> int:
        return len(self.obstacles)

    def packed(self) -> PackedShapes:
        """The shapes as flat arrays for the compiled scan (:func:`robotnav.sim.raycast.scan_kernel`).

        ``kind`` (0 circle, 1 box), ``mode`` (0 once, 1 loop, 2 pingpong), ``par`` rows (a, b,
        speed, start delay, extent) with a = radius or half x and b = half y, then each shape's
        ``first`` index and ``count`` of waypoints in the concatenated ``cum`` (arc length at each
        waypoint), ``xs`` and ``ys``.
        """
        if self._packed is None:
            obs = self.obstacles
            kind = np.array([0 if o.shape == "circle" else 1 for o in obs], dtype=np.int64)
            mode = np.array([_MODES[o.mode] for o in obs], dtype=np.int64)
            par = np.array([[o.radius_m if o.shape == "circle" else o.half_x_m, o.half_y_m,
                             o.speed_mps, o.start_delay_s, o.extent_m] for o in obs],
                           dtype=float).reshape(-1, 5)
            count = np.array([len(o._cum) for o in obs], dtype=np.int64)
            first = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int64) if obs else count
            cum = np.array([v for o in obs for v in o._cum], dtype=float)
            xs = np.array([v for o in obs for v in o._xs], dtype=float)
            ys = np.array([v for o in obs for v in o._ys], dtype=float)
            self._packed = (kind, mode, np.ascontiguousarray(par), first, count, cum, xs, ys)
        return self._packed

    def states(self, t: float) -> np.ndarray:
        """(M, 4) rows of x, y, vx, vy at time ``t``, in the order of ``obstacles``."""
        return np.array([o.position(t) + o.velocity(t) for o in self.obstacles],
                        dtype=float).reshape(-1, 4)

    def nearest(self, px: float, py: float, t: float) -> tuple[float, int]:
        """Smallest signed distance from a point to any obstacle at ``t``, and its index (-1: none)."""
        best, which = math.inf, -1
        for i, o in enumerate(self.obstacles):
            d = o.signed_distance(px, py, t)
            if d < best:
                best, which = d, i
        return best, which

    def ray_ranges(self, ox, oy, angles, times) -> np.ndarray:
        """Range (m) along each beam to the nearest obstacle, each beam at its own time; inf = miss.

        ``ox, oy, angles, times`` are (N,) arrays (per-beam origin, world angle and time). Each
        obstacle is intersected only with the beams whose direction can reach it (a cone around
        its bearing, widened by how far the laser and the obstacle move during the scan), so a
        scan costs little more with obstacles than without.
        """
        angles = np.asarray(angles, dtype=float)
        out = np.full(angles.size, np.inf)
        if not self.obstacles or angles.size == 0:
            return out
        ox = np.asarray(ox, dtype=float)
        oy = np.asarray(oy, dtype=float)
        times = np.asarray(times, dtype=float)
        mx, my = float(ox.mean()), float(oy.mean())
        spread = float(np.max(np.hypot(ox - mx, oy - my)))
        t_mid = 0.5 * (float(times.min()) + float(times.max()))
        span = float(times.max()) - float(times.min())
        for o in self.obstacles:  # a handful of obstacles; each vectorised over its beams
            cx, cy = o.position(t_mid)
            dist = math.hypot(cx - mx, cy - my)
            reach = o.extent_m + spread + o.speed_mps * span + 1e-6
            if dist <= reach:
                sel = np.arange(angles.size)
            else:
                half = math.asin(min(1.0, reach / dist)) + 1e-9
                bearing = math.atan2(cy - my, cx - mx)
                dev = np.abs(np.remainder(angles - bearing + math.pi, 2 * math.pi) - math.pi)
                sel = np.flatnonzero(dev <= half)
                if sel.size == 0:
                    continue
            px, py = o.positions(times[sel])
            a = angles[sel]
            dx, dy = np.cos(a), np.sin(a)
            if o.shape == "circle":
                r = ray_circles(ox[sel], oy[sel], dx, dy, px, py, o.radius_m)
            else:
                r = ray_boxes(ox[sel], oy[sel], dx, dy, px, py, o.half_x_m, o.half_y_m)
            out[sel] = np.minimum(out[sel], r)
        return out

    def ray_ranges_all(self, ox, oy, angles, times) -> np.ndarray:
        """The same without the cone test: every beam against every obstacle, (N, M) at once."""
        n = np.asarray(angles).size
        out = np.full(n, np.inf)
        if not self.obstacles:
            return out
        ox = np.asarray(ox, dtype=float).reshape(-1, 1)
        oy = np.asarray(oy, dtype=float).reshape(-1, 1)
        dx = np.cos(angles).reshape(-1, 1)
        dy = np.sin(angles).reshape(-1, 1)
        times = np.asarray(times, dtype=float)
        if self._circles:
            cx, cy = self._centres(self._circles, times)
            out = np.minimum(out, ray_circles(ox, oy, dx, dy, cx, cy, self._radius).min(axis=1))
        if self._boxes:
            cx, cy = self._centres(self._boxes, times)
            out = np.minimum(out, ray_boxes(ox, oy, dx, dy, cx, cy, self._hx, self._hy).min(axis=1))
        return out

    @staticmethod
    def _centres(group: list[Obstacle], times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cx = np.empty((times.size, len(group)))
        cy = np.empty((times.size, len(group)))
        for j, o in enumerate(group):  # per obstacle (a handful), each vectorised over beams
            cx[:, j], cy[:, j] = o.positions(times)
        return cx, cy
