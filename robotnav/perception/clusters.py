"""Clusters of scan points that the static map does not explain.

Points are rasterised on a fine grid of cells ``link_m / 2`` and grouped by connected components
(8-connected, numbered as ``scipy.ndimage.label`` numbers them, after growing every cell by one cell toward +x and +y, so
that cells up to two apart each way connect): points closer
than ``link_m`` always share a cluster, points farther than ``1.5 * sqrt(2) * link_m`` never do.
Explained points (on mapped walls) take part in the labelling: a component that touches one is a
continuation of mapped structure (typically a wall seen through a slightly wrong pose estimate,
whose error grows with range) and is not reported; objects standing free of the walls are. So is an
object standing close to a wall (0.15-0.2 m off it: its points and the wall's link, and its own
flank nearest the wall is explained): a displaced wall drifts off the map gently, at the slope of the
heading error, while an object rises off it steeply. A component whose points' distances from the
map span at least ``_RELIEF_M`` and at least ``_RELIEF_SLOPE`` times the diagonal of its bounding box
stands off the map and is kept. Measured on synthetic scans: a person 0.15-0.2 m from a wall, seen
along it, rises 0.27-0.4 m at slopes of 0.65-0.95 (a box seen obliquely, 0.3 m at 0.55); walls seen
through a pose estimate drifting by 3 cm and 2 degrees rise at most 0.32 m, at slopes below 0.3
wherever they rise 0.2 m, and at most 0.19 m where the slope exceeds 0.3.

A lidar sees a round object from one side only, so the mean of its points lies in front of its
centre: for beams evenly spread across a circle of radius R, by R*pi/4 toward the sensor. Each
cluster's radius is estimated from its width across the line of sight (plus one beam spacing,
since the outermost beams fall inside the edges), and its centre is pushed away from the sensor
by R*pi/4.

A cluster is *clipped* when something closer hides part of it: a return just beyond either end
of its arc of bearings (within ``_CLIP_WINDOW_BEAMS`` beam spacings) is nearer than its nearest point
by more than ``_CLIP_MARGIN_M`` (+ ``_CLIP_MARGIN_PER_M`` per metre: range noise). Its visible part
then shrinks or grows as the occluder's edge sweeps across it, which moves the centre across the
line of sight although the object may stand still; the tracker trusts such a cluster only along
the line of sight (its near face is still measured).

The work is one compiled kernel, :func:`robotnav.perception._scan_kernels.clusters`.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from robotnav.perception import _scan_kernels as _kernels

_CLIP_WINDOW_BEAMS = 3.5   # one dropped-out beam between the cluster and its occluder still counts
_CLIP_MARGIN_M = 0.10
_CLIP_MARGIN_PER_M = 0.02
_RELIEF_M = 0.2         # a component touching the map but rising this far off it ...
_RELIEF_SLOPE = 0.4     # ... this steeply is an object beside the map, not a displaced wall


@dataclasses.dataclass(frozen=True, eq=False)
class Cluster:
    """A free-standing group of unexplained points (map frame)."""

    centre: np.ndarray      # estimated centre of the object (bias-corrected)
    radius: float           # estimated radius (m)
    count: int              # number of points
    centroid: np.ndarray    # plain mean of the points
    dt: float = 0.0         # mean time its points were measured, relative to the scan's t_ref
    range_m: float = 0.0    # distance of its centre from the sensor
    los: np.ndarray | None = None  # unit vector from the sensor toward it
    clipped: bool = False   # partly hidden behind something closer (see the module doc)

    @property
    def xy(self) -> np.ndarray:
        return self.centre


@dataclasses.dataclass(frozen=True)
class ClusterResult:
    clusters: list[Cluster]
    attached: int           # components dropped because they touch mapped structure
    small: int              # components dropped for having too few points


def find_clusters(points: np.ndarray, unexplained: np.ndarray, sensor_xy: np.ndarray,
                  angle_increment: float, link_m: float, min_points: int,
                  dt: np.ndarray | None = None, d_map: np.ndarray | None = None) -> ClusterResult:
    """Cluster the ``unexplained`` subset of ``points`` (N, 2); see the module doc.

    ``dt`` (N,) are the points' measurement times relative to the scan reference time; ``d_map``
    (N,) their distances from the map's obstacles: with it, a component that stands up off the map
    is kept although it touches mapped structure (see the module doc).
    """
    if not unexplained.any():
        return ClusterResult([], 0, 0)
    n = points.shape[0]
    centre, radius, count, mean, mdt, dist, u, clipped, n_attached, n_small = _kernels.clusters(
        np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(unexplained, dtype=bool),
        float(sensor_xy[0]), float(sensor_xy[1]), float(angle_increment), float(link_m), int(min_points),
        np.zeros(n) if dt is None else np.ascontiguousarray(dt, dtype=float),
        np.zeros(n) if d_map is None else np.ascontiguousarray(d_map, dtype=float), d_map is not None,
        _RELIEF_M, _RELIEF_SLOPE, _CLIP_WINDOW_BEAMS, _CLIP_MARGIN_M, _CLIP_MARGIN_PER_M)
    clusters = [Cluster(centre=centre[i], radius=r, count=c, centroid=mean[i], dt=t, range_m=d, los=u[i],
                        clipped=k) for i, (r, c, t, d, k) in enumerate(zip(
                            radius.tolist(), count.tolist(), mdt.tolist(), dist.tolist(), clipped.tolist(),
                            strict=True))]
    return ClusterResult(clusters, int(n_attached), int(n_small))
