"""Perception: one call per scan turns it into points, a costmap and tracks of moving obstacles.

``update(scan, pose, twist)`` takes ``pose`` = the base pose estimate at the *end* of the scan
(``scan.stamp + max(scan.time_offsets)``, :func:`reference_time`) and the body twist held during
the revolution; construct with ``pose_at="start"`` to pass the pose at ``scan.stamp`` instead.

Per scan: de-skewed points; points within ``footprint_radius_m`` of the base are self-hits and
ignored; the local layer is updated (endpoints farther than ``layer_ignore_within_m +
layer_ignore_per_m * range`` from mapped obstacles mark, every beam clears);
points the static map does not explain (farther than ``dynamic_threshold_m +
dynamic_threshold_per_m * range`` from it, even allowing ``heading_tolerance_deg`` of heading error:
:mod:`robotnav.perception.explain`) are clustered and tracked.

The costmap (static map ∪ local layer, with the static map's geometry) and its distance field are
built lazily, only when asked for and only when the layer's obstacle cells changed since the last
build; the field is the static one updated around the layer's cells only (a small EDT). Not thread-safe: call from the control
loop and hand the returned (immutable) grid to a planner worker.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np

from robotnav.core.types import ZERO_TWIST, LaserScan, Pose2D, Twist2D
from robotnav.maps.grid import DistanceField, OccupancyGrid
from robotnav.perception import _costmap_kernels, _scan_kernels, explain
from robotnav.perception.clusters import Cluster, find_clusters
from robotnav.perception.local_layer import LocalLayer
from robotnav.perception.params import PerceptionParams
from robotnav.perception.scan_points import BeamTrig, scan_to_map_points
from robotnav.perception.tracking import Track, Tracker
from robotnav.perception.union_field import union_field_values, with_extra_cells


@dataclasses.dataclass(frozen=True, eq=False)
class PerceptionOutput:
    """What one scan produced. ``unexplained`` flags the rows of ``points_map`` off the map."""

    stamp: float
    points_map: np.ndarray
    points_base: np.ndarray
    invalid_count: int
    clusters: list[Cluster]
    unexplained: np.ndarray


class Perception:
    def __init__(self, params: PerceptionParams, static_grid: OccupancyGrid,
                 footprint_radius_m: float, pose_at: Literal["end", "start"] = "end") -> None:
        self.params = params
        self.static_grid = static_grid
        self.footprint_radius_m = float(footprint_radius_m)
        self.pose_at = pose_at
        self._static_field = static_grid.distance
        self._static_max = float(self._static_field.values.max())
        self._beam_trig = BeamTrig()
        _scan_kernels.warm_up()  # compiled once per machine (``robotnav warmup``), loaded after
        _costmap_kernels.warm_up()
        self.layer = LocalLayer(params, static_grid.origin)
        self._layer_due: tuple | None = None  # a deferred layer update's arguments
        self.tracker = Tracker(params)
        self._costmap = static_grid
        self._costmap_box = _NO_BOX  # rows r0:r1, columns c0:c1 holding every cell it adds to the map
        self._field_due: tuple[np.ndarray, tuple[int, int, int, int]] | None = None  # its field's extra cells, box
        self._extra_cells: tuple[np.ndarray, np.ndarray] | None = None  # their rows and columns
        self._costmap_version = self.layer.version
        self._counters = {"scans": 0, "points_valid": 0, "points_invalid": 0, "points_self": 0,
                          "points_unexplained": 0, "clusters": 0, "clusters_attached_to_map": 0,
                          "clusters_too_few_points": 0, "costmap_rebuilds": 0, "local_clears": 0}

    # per scan --------------------------------------------------------------------------------
    def update(self, scan: LaserScan, pose: Pose2D, twist: Twist2D = ZERO_TWIST, *,
               defer_layer: bool = False) -> PerceptionOutput:
        """Points, clusters and tracks of ``scan``; its local-layer update too, unless
        ``defer_layer``: then that waits for :meth:`apply_deferred_layer` (or the next update, or
        is dropped by :meth:`clear_local`), and until then the layer and the costmap are the ones
        of the scan before. Either way the layer ends up the same, bit for bit: its update depends
        on the scan's stamp, not on when it runs. (The control loop defers it to the next cycle,
        which has no scan to process: the DWA reads the scan's points and the tracks, not the
        layer, so only a replan or the blocked-path check in the scan's own cycle sees the layer
        one scan old.)"""
        self.apply_deferred_layer()
        p = self.params
        mp = scan_to_map_points(scan, pose, twist, self._static_field, self.pose_at, self._beam_trig,
                                self.footprint_radius_m, p.layer_ignore_within_m, p.layer_ignore_per_m,
                                p.tracking_range_m)
        sp, d_map, real, mark, near = mp.points, mp.d_map, mp.real, mp.mark, mp.near
        pb, pm, r = sp.points_base, sp.points_map, sp.ranges
        due = (sp.t_ref, pm, mark, sp.sensor_map, sp.angle_increment)
        if defer_layer:
            self._layer_due = due
        else:
            self.layer.update(*due)
        unexplained = near & explain.unexplained(
            self._static_field, pm, sp.sensor_map, r, np.where(near, d_map, 0.0),
            p.dynamic_threshold_m, p.dynamic_threshold_per_m, math.radians(p.heading_tolerance_deg))
        res = find_clusters(pm[near], unexplained[near], sp.sensor_map, sp.angle_increment,
                            p.cluster_link_m, p.min_cluster_points, sp.dt[near], d_map[near])
        self.tracker.update(sp.t_ref, res.clusters)
        c = self._counters
        c["scans"] += 1
        c["points_valid"] += int(r.size)
        c["points_invalid"] += sp.invalid_count
        c["points_self"] += int(r.size - np.count_nonzero(real))
        c["points_unexplained"] += int(np.count_nonzero(unexplained))
        c["clusters"] += len(res.clusters)
        c["clusters_attached_to_map"] += res.attached
        c["clusters_too_few_points"] += res.small
        return PerceptionOutput(stamp=sp.t_ref, points_map=pm, points_base=pb,
                                invalid_count=sp.invalid_count, clusters=res.clusters,
                                unexplained=unexplained)

    def apply_deferred_layer(self) -> None:
        """The local-layer update an ``update(..., defer_layer=True)`` left, if any."""
        due, self._layer_due = self._layer_due, None
        if due is not None:
            self.layer.update(*due)

    # what the navigator asks for ------------------------------------------------------------
    def costmap(self) -> OccupancyGrid:
        """Static map ∪ local obstacle layer, with the static map's geometry; its ``distance``
        is filled in (:mod:`robotnav.perception.union_field`: a windowed update of the static
        field, identical to a whole-map EDT), so neither this loop nor a planner worker pays for a
        whole-map distance transform."""
        self._union()
        if self._field_due is not None:
            extra, box = self._field_due
            self._field_due = None
            # OccupancyGrid.distance is a functools.cached_property: its value lives in the instance dict
            self._costmap.__dict__["distance"] = union_field_values(self.static_grid, extra, box, self._static_max)
        return self._costmap

    def costmap_field(self) -> DistanceField:
        """Clearance field of :meth:`costmap` (computed once per costmap)."""
        return self.costmap().distance

    def clearance_at(self, xy: np.ndarray) -> np.ndarray:
        """``costmap_field().distance_at(xy)``, the same values, without building the field when
        it is not built yet: each of the few cells a lookup reads is the static field's value or
        the distance to the layer's nearest extra cell (the navigator's blocked-path check asks
        every 0.25 s, at some twenty points)."""
        self._union()
        if self._field_due is None:
            return _scan_kernels.distance_at(self._costmap.distance, xy)
        cells = self._extra_cells
        if cells is None:
            extra, (y0, y1, x0, x1) = self._field_due
            rows, cols = np.nonzero(extra[y0:y1 + 1, x0:x1 + 1])
            cells = self._extra_cells = (rows + y0, cols + x0)
        return _scan_kernels.union_distance_at(self._static_field, cells[0], cells[1], xy)

    def _union(self) -> None:
        """The costmap's cells for the layer as it is now (its field is filled by :meth:`costmap`)."""
        if self._costmap_version == self.layer.version:
            return
        self._costmap_version = self.layer.version
        static = self.static_grid
        # only where the layer covers cells now, or the current costmap differs from the map
        win = self.layer.cover_window(static)
        r0, r1, c0, c1 = _union_box(win, self._costmap_box)
        occ, differs, added, extra, *box = _costmap_kernels.union_cells(
            static.occupied, self.layer.overlay(static), static.blocked, self._costmap.occupied,
            r0, r1, c0, c1)
        if not differs:
            return
        self._counters["costmap_rebuilds"] += 1
        self._field_due, self._extra_cells = None, None
        if not added:
            self._costmap, self._costmap_box = static, _NO_BOX
            return
        self._costmap_box = win
        if box[1] < box[0] or not static.blocked.any():  # the field at once (no extra cells, or no map)
            self._costmap = with_extra_cells(static, occ, extra, tuple(box), self._static_max)
        else:  # its clearance field from the static one, updated near the layer only, when asked
            self._costmap = static.with_occupied(occ)
            self._field_due = (extra, tuple(box))

    def moving_tracks(self, t: float) -> list[Track]:
        """Confirmed moving tracks predicted to time ``t``."""
        return self.tracker.moving_tracks(t)

    def tracks(self) -> list[Track]:
        """All current tracks (tentative, static and moving) at the last scan time."""
        return self.tracker.tracks()

    def clear_local(self) -> None:
        """Recovery behaviour: forget the local obstacle layer (a deferred update of it too)."""
        self._layer_due = None
        self.layer.clear()
        self._counters["local_clears"] += 1

    def stats(self) -> dict:
        out = dict(self._counters)
        out.update(self.tracker.counters)
        out["tracks"] = len(self.tracker)
        out["layer_obstacle_cells"] = int(np.count_nonzero(self.layer.occupied()))
        return out


_NO_BOX = (0, 0, 0, 0)


def _union_box(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    """The bounding box of two boxes (rows r0:r1, columns c0:c1; an empty one, r1 <= r0 or
    c1 <= c0, adds nothing)."""
    if a[1] <= a[0] or a[3] <= a[2]:
        return b
    if b[1] <= b[0] or b[3] <= b[2]:
        return a
    return min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3])
