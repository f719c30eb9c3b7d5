"""Local goals from the key points of the global path (paper Fig. 14).

The local goal is the next key point ahead of the robot, however far (the hybrid's default,
``lookahead_m`` = inf: DWA heads straight for it, so the driven path is the key points' polyline
and turns only where the plan turns). With a finite ``lookahead_m``, a key point farther than that
is replaced by the point of the path at the lookahead distance ahead of the robot, so that DWA
follows the (smoothed) path rather than cutting across; every bend of the smoothed path then
becomes a turn of the driven one. Key points advance as the robot passes them; the last local goal
is the goal itself.

A smoother goal sequence (``blend_m`` > ``reached_m``): inside ``blend_m`` of the current key
point the local goal slides along the next segment, reaching the next key point as the robot comes
within ``reached_m``, so the direction to the local goal turns gradually (one rounded turn) instead
of jumping when the key point is passed.
"""

from __future__ import annotations

import math

import numpy as np

from robotnav.core.types import Path
from robotnav.navigation import _path_kernels


class LocalGoalSelector:
    def __init__(self, path: Path, lookahead_m: float, reached_m: float, lookbehind_m: float = 0.5,
                 blend_m: float = 0.0) -> None:
        pts = np.asarray(path.points, dtype=float)
        if len(pts) == 0:
            raise ValueError("empty path")
        self.points = pts
        kp = np.asarray(path.key_points, dtype=float)
        self.key_points = kp if len(kp) else pts[[0, -1]]
        self.lookahead_m = lookahead_m
        self.reached_m = reached_m
        self.lookbehind_m = lookbehind_m
        self.blend_m = blend_m
        seg = np.diff(pts, axis=0)
        self._seg_len = np.hypot(seg[:, 0], seg[:, 1])
        self._cum = np.concatenate([[0.0], np.cumsum(self._seg_len)])
        # arc length of each key point along the dense path
        self._kp_s = _path_kernels.key_point_arcs(pts, self._cum, np.array(self.key_points, dtype=float))
        self._kp_xy = self.key_points.tolist()  # the key points as floats, for update's checks
        self._k = 1 if len(self.key_points) > 1 else 0
        self._s = 0.0  # progress along the path (monotone)
        self._one = np.zeros(1)  # point_at's argument for the kernel
        # the last projection (x, y, s_min, s, d): the navigator projects the same pose twice a
        # cycle (the replan check, then update) and the answer depends on nothing else
        self._last_projection: tuple[float, float, float, float, float] | None = None

    @property
    def goal(self) -> np.ndarray:
        return self.points[-1]

    def progress_m(self) -> float:
        return self._s

    def remaining_m(self, xy) -> float:
        """How far the robot at ``xy`` has to go along the path: to the path, then to its end."""
        s, d = self._project(np.asarray(xy, dtype=float))
        return d + float(self._cum[-1]) - s

    def distance_from_path(self, xy) -> float:
        return float(self._project(np.asarray(xy, dtype=float))[1])

    def _project(self, xy: np.ndarray) -> tuple[float, float]:
        """Arc length of the closest path point to ``xy`` and the distance to it."""
        pts = self.points
        if len(pts) == 1:
            return 0.0, float(np.hypot(*(xy - pts[0])))
        # every segment's closest point, clamped to the segment; only those at most lookbehind_m
        # behind the current progress count: never jump back along a looping path (compiled)
        x, y, s_min = float(xy[0]), float(xy[1]), self._s - self.lookbehind_m
        last = self._last_projection
        if last is not None and _same(last[0], x) and _same(last[1], y) and _same(last[2], s_min):
            return last[3], last[4]
        s, dist, _ = _path_kernels.project(pts, self._cum, self._seg_len, x, y, s_min)
        self._last_projection = (x, y, s_min, float(s), float(dist))
        return float(s), float(dist)

    def point_at(self, s: float) -> np.ndarray:
        """The path point at arc length ``s`` (clamped to the path)."""
        if len(self.points) > 1:  # compiled: the arithmetic of point_at_numpy without its numpy calls
            self._one[0] = s
            return _path_kernels.points_at(self.points, self._cum, self._seg_len, self._one)[0]
        return self.points[0]

    def point_at_numpy(self, s: float) -> np.ndarray:
        """:meth:`point_at` in numpy (the compiled lookup's reference, tests/test_nav_kernels.py)."""
        s = min(max(s, 0.0), float(self._cum[-1]))
        i = int(np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self.points) - 2)) if len(self.points) > 1 else 0
        if len(self.points) == 1:
            return self.points[0]
        t = (s - self._cum[i]) / max(self._seg_len[i], 1e-12)
        return self.points[i] + (self.points[i + 1] - self.points[i]) * min(max(t, 0.0), 1.0)

    def points_at(self, s: np.ndarray) -> np.ndarray:
        """:meth:`point_at` of every arc length in ``s`` (1-D), as one (N, 2) array."""
        if len(self.points) > 1:  # compiled, the same arithmetic
            return _path_kernels.points_at(self.points, self._cum, self._seg_len,
                                           np.ascontiguousarray(s, dtype=float).reshape(-1))
        s = np.clip(np.asarray(s, dtype=float), 0.0, float(self._cum[-1]))
        if len(self.points) == 1:
            return np.repeat(self.points[:1], len(s), axis=0)
        i = np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self.points) - 2)
        t = (s - self._cum[i]) / np.maximum(self._seg_len[i], 1e-12)
        t = np.clip(t, 0.0, 1.0)
        return self.points[i] + (self.points[i + 1] - self.points[i]) * t[:, None]

    def update(self, xy) -> np.ndarray:
        """Advance with the robot at ``xy`` and return the current local goal (x, y)."""
        xy = np.asarray(xy, dtype=float)
        s, _ = self._project(xy)
        self._s = max(self._s, s)
        n = len(self.key_points)
        x, y, kps = float(xy[0]), float(xy[1]), self._kp_xy
        # np.hypot of floats: the same libm hypot as of the arrays' elements (math.hypot is not)
        while self._k < n - 1 and (np.hypot(kps[self._k][0] - x, kps[self._k][1] - y) < self.reached_m
                                   or self._kp_s[self._k] <= self._s):
            self._k += 1
        kp = self.key_points[self._k]
        d = float(np.hypot(kps[self._k][0] - x, kps[self._k][1] - y))
        if d <= self.lookahead_m:
            if self._k < n - 1 and d < self.blend_m and self.blend_m > self.reached_m:
                f = min(max((self.blend_m - d) / (self.blend_m - self.reached_m), 0.0), 1.0)
                return kp + f * (self.key_points[self._k + 1] - kp)
            return kp.copy()
        return self.point_at(self._s + self.lookahead_m)


def _same(a: float, b: float) -> bool:
    """``a`` and ``b`` are the same float (0.0 and -0.0 are not)."""
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b)
