"""Path metrics, for planned paths and for driven trajectories (paper Tables 1 and 3).

Definitions (all on polylines in the map frame, metres and radians):

* ``length_m``: sum of segment lengths.
* ``turning_points``: interior vertices whose heading change exceeds a threshold (10 degrees by
  default). For a planned path the vertices are its key points. For a driven trajectory the
  polyline is first simplified (Douglas-Peucker) and heading changes of one sign closer than
  ``merge_within_m`` along the path count as one turn (a rounded corner is one turn).
* ``total_turn_rad``: sum of absolute heading changes along the polyline.
* ``max_curvature_inv_m``: the polyline resampled every ``spacing_m`` (5 cm), curvature at each
  sample = heading change / mean length of its two segments. A sharp corner of angle a reads
  about a / 0.05 m; an arc of radius r reads 1 / r.
* ``min_clearance_m``: smallest distance-field value (bilinear, metres to the nearest blocked cell
  centre) at points at most a quarter cell apart along the polyline.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robotnav.maps.grid import DistanceField

TURN_THRESHOLD_RAD = math.radians(10.0)
CURVATURE_SPACING_M = 0.05


def _clean(xy) -> np.ndarray:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) < 2:
        return xy
    keep = np.ones(len(xy), dtype=bool)
    keep[1:] = np.hypot(*np.diff(xy, axis=0).T) > 1e-12
    return xy[keep]


def path_length(xy) -> float:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) < 2:
        return 0.0
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))


def heading_changes(xy) -> np.ndarray:
    """Signed heading change (rad, wrapped) at each interior vertex (zero-length segments dropped)."""
    xy = _clean(xy)
    if len(xy) < 3:
        return np.zeros(0)
    d = np.diff(xy, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    return np.angle(np.exp(1j * np.diff(h)))


def total_turn_rad(xy) -> float:
    return float(np.sum(np.abs(heading_changes(xy))))


def turning_points(xy, threshold_rad: float = TURN_THRESHOLD_RAD, merge_within_m: float = 0.0) -> int:
    """Number of turns: heading changes above ``threshold_rad`` at the vertices of ``xy``.

    With ``merge_within_m`` > 0, consecutive changes of the same sign whose vertices are closer
    than that along the polyline are summed into one turn before the threshold applies.
    """
    xy = _clean(xy)
    dh = heading_changes(xy)
    if dh.size == 0:
        return 0
    if merge_within_m <= 0:
        return int(np.count_nonzero(np.abs(dh) > threshold_rad))
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])[1:-1]
    count = 0
    acc, last_s = dh[0], s[0]
    for a, si in zip(dh[1:], s[1:], strict=True):
        if np.sign(a) == np.sign(acc) and si - last_s <= merge_within_m:
            acc += a
        else:
            count += abs(acc) > threshold_rad
            acc = a
        last_s = si
    count += abs(acc) > threshold_rad
    return int(count)


def resample(xy, spacing_m: float) -> np.ndarray:
    """Points every ``spacing_m`` along the polyline (the end point included)."""
    xy = _clean(xy)
    if len(xy) < 2:
        return xy
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    n = max(2, int(math.ceil(s[-1] / spacing_m)) + 1)
    q = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(q, s, xy[:, 0]), np.interp(q, s, xy[:, 1])], axis=-1)


def max_curvature(xy, spacing_m: float = CURVATURE_SPACING_M) -> float:
    r = resample(xy, spacing_m)
    if len(r) < 3:
        return 0.0
    seg = np.hypot(*np.diff(r, axis=0).T)
    dh = np.abs(heading_changes(r))
    return float(np.max(dh / (0.5 * (seg[:-1] + seg[1:]))))


def densify(xy, max_step_m: float) -> np.ndarray:
    """The polyline with extra points so that consecutive points are at most ``max_step_m`` apart."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if len(xy) < 2:
        return xy
    d = np.diff(xy, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(d[:, 0], d[:, 1]) / max_step_m).astype(np.int64))
    seg = np.repeat(np.arange(len(d)), n)
    t = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / n[seg]
    pts = xy[seg] + t[:, None] * d[seg]
    return np.vstack([pts, xy[-1:]])


def min_clearance(xy, distance_field: DistanceField) -> float:
    pts = densify(xy, distance_field.resolution / 4.0)
    if len(pts) == 0:
        return float("nan")
    return float(np.min(distance_field.distance_at(pts)))


def douglas_peucker(xy, tolerance_m: float) -> np.ndarray:
    """Ramer-Douglas-Peucker simplification: the kept vertices of ``xy`` (end points always kept)."""
    xy = _clean(xy)
    n = len(xy)
    if n < 3:
        return xy
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = xy[i], xy[j]
        seg = b - a
        ll = math.hypot(seg[0], seg[1])
        p = xy[i + 1:j] - a
        if ll < 1e-12:
            dist = np.hypot(p[:, 0], p[:, 1])
        else:
            dist = np.abs(seg[0] * p[:, 1] - seg[1] * p[:, 0]) / ll
        k = int(np.argmax(dist))
        if dist[k] > tolerance_m:
            m = i + 1 + k
            keep[m] = True
            stack.append((i, m))
            stack.append((m, j))
    return xy[keep]


@dataclasses.dataclass(frozen=True)
class PathMetrics:
    """The metrics of a planned path; its fields are the keys of ``robotnav plan --json``."""

    length_m: float
    turning_points: int
    total_turn_rad: float
    max_curvature_inv_m: float
    min_clearance_m: float
    path_nodes: int
    expanded_nodes: int
    plan_time_ms: float

    def as_dict(self) -> dict[str, float]:
        """The fields by name (JSON-ready; the counts stay ints)."""
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True, eq=False)
class TrajectoryMetrics:
    """The metrics of a driven trajectory (see :func:`trajectory_metrics`)."""

    length_m: float
    turning_points: int
    total_turn_rad: float
    max_curvature_inv_m: float
    min_clearance_m: float
    key_points: np.ndarray  # the simplified vertices, (K, 2)


def path_metrics(points, key_points, distance_field: DistanceField | None, *,
                 turn_threshold_rad: float = TURN_THRESHOLD_RAD, path_nodes: int = 0,
                 expanded_nodes: int = 0, plan_time_ms: float = 0.0) -> PathMetrics:
    """The metrics of a planned path (the keys of ``robotnav plan --json``)."""
    return PathMetrics(
        length_m=path_length(points),
        turning_points=turning_points(key_points, turn_threshold_rad),
        total_turn_rad=total_turn_rad(points),
        max_curvature_inv_m=max_curvature(points),
        min_clearance_m=min_clearance(points, distance_field) if distance_field is not None else float("nan"),
        path_nodes=int(path_nodes),
        expanded_nodes=int(expanded_nodes),
        plan_time_ms=float(plan_time_ms),
    )


def trajectory_metrics(xy, distance_field: DistanceField | None = None, *,
                       dp_tolerance_m: float = 0.03, turn_threshold_rad: float = TURN_THRESHOLD_RAD,
                       merge_within_m: float = 0.5, spacing_m: float = CURVATURE_SPACING_M,
                       smoothing_window_m: float = 0.3) -> TrajectoryMetrics:
    """Metrics of a driven trajectory: a dense, slightly noisy polyline (e.g. from the simulator).

    The trajectory is resampled every ``spacing_m`` and smoothed with a Savitzky-Golay filter
    over ``smoothing_window_m`` (0 disables it); length and curvature come from that curve. That
    curve simplified by Douglas-Peucker with ``dp_tolerance_m`` gives the turning points (heading
    changes above ``turn_threshold_rad``, same-sign changes within ``merge_within_m`` merged) and
    the total turn (noise would inflate a sum over the dense curve). Min clearance is taken on
    the raw points.
    """
    raw = _clean(xy)
    r = resample(raw, spacing_m)
    win = int(round(smoothing_window_m / spacing_m)) | 1
    if smoothing_window_m > 0 and len(r) > win >= 5:
        # here, not at the top: scipy.signal adds ~0.4 s (at load 16; its docstrings are parsed at
        # import) to every start of run and serve, whose planners import this module for path_metrics
        from scipy.signal import savgol_filter

        r = np.stack([savgol_filter(r[:, 0], win, 2, mode="interp"),
                      savgol_filter(r[:, 1], win, 2, mode="interp")], axis=-1)
        r[0], r[-1] = raw[0], raw[-1]
    simple = douglas_peucker(r, dp_tolerance_m)
    return TrajectoryMetrics(
        length_m=path_length(r),
        turning_points=turning_points(simple, turn_threshold_rad, merge_within_m),
        total_turn_rad=total_turn_rad(simple),
        max_curvature_inv_m=max_curvature(r, spacing_m),
        min_clearance_m=min_clearance(raw, distance_field) if distance_field is not None else float("nan"),
        key_points=simple,
    )
