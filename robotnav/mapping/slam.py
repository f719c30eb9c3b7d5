"""The mapper: scans and odometry in, a pose in the map frame and an occupancy grid out.

Per scan (front end): the odometry pose is carried into the map frame by the current
``map_from_odom`` correction and aligned to the *local* map being built (the cells hit by the last
``local_window`` keyframes) with the localiser's Gauss–Newton matcher on a likelihood field
(:class:`robotnav.localization.scanmatch.ScanMatcher`); the result updates the correction. A scan
the matcher rejects (too few points, a corridor it cannot pin) leaves the odometry's pose.

Keyframes (every ``keyframe_dist_m`` / ``keyframe_yaw_rad``) are integrated into the log-odds grid
and become nodes of a pose graph, linked in sequence by the front end's relative poses. When the
robot comes back within ``loop_radius_m`` of a keyframe made long ago (``loop_min_gap`` keyframes,
``loop_min_travel_m`` driven), the keyframe's scan is matched, with a coarse search first, against
a submap of that old keyframe and its neighbours (built as the front end builds its local map): an
accepted match is a loop edge, the graph is optimised (:mod:`robotnav.mapping.posegraph`) and the
grid rebuilt from every keyframe at its corrected pose. That work (a coarse search, a sparse
least-squares solve, a grid rebuild: over 100 ms on the Pi) runs on a worker thread on a
snapshot of the keyframes' poses, while scans keep arriving; its result is applied when the next keyframe is made
(``loop_apply_after``), waiting for the worker if it is not done, so the outcome does not depend on
the thread's timing. Applying it moves the keyframes made meanwhile, the current pose and the
odometry correction by the correction of the keyframe the loop was closed at. Matching against the local map rather than the whole map keeps the
drift of a long loop visible to the loop closure instead of smearing it into the map's old part.

The map's frame is the frame of the initial pose: the first keyframe is at ``initial_pose``.
Memory is bounded by ``max_keyframes`` (beyond it scans still localise but are not kept).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time

import numpy as np

from robotnav.core.types import Pose2D
from robotnav.localization.params import ScanMatchParams
from robotnav.localization.scanmatch import ScanMatcher
from robotnav.mapping import icp
from robotnav.mapping.grid import LogOddsGrid, grid_for
from robotnav.mapping.params import MappingParams
from robotnav.mapping.posegraph import Edge, optimize, relative
from robotnav.maps.grid import OccupancyGrid


@dataclasses.dataclass(eq=False)
class Keyframe:
    index: int
    pose: Pose2D            # map frame, corrected by loop closures
    odom: Pose2D            # odometry frame, as measured
    hits_base: np.ndarray   # (K, 2) beam endpoints in base_link
    free_base: np.ndarray   # (F, 2) ends of the no-return beams' cleared stretch, base_link
    sensor_base: np.ndarray  # (2,) the laser in base_link
    travel_m: float         # distance driven from the first keyframe


@dataclasses.dataclass(frozen=True)
class MapperStats:
    scans: int
    keyframes: int
    loop_closures: int
    loop_attempts: int
    matches_accepted: int
    matches_rejected: int
    area_m2: float
    pose: Pose2D
    travel_m: float

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["pose"] = [round(self.pose.x, 4), round(self.pose.y, 4), round(self.pose.yaw, 4)]
        d["area_m2"] = round(self.area_m2, 3)
        d["travel_m"] = round(self.travel_m, 3)
        return d


class _LoopJob:
    """A loop closure being computed on a worker thread from a snapshot of the keyframes' poses."""

    def __init__(self, k: int, poses: np.ndarray) -> None:
        self.k = k
        self.poses = poses                 # (k + 1, 3) the poses it started from
        self.result: tuple[Edge, np.ndarray, LogOddsGrid] | None = None
        self.thread: threading.Thread | None = None


def _pose_array(poses: list[Pose2D]) -> np.ndarray:
    return np.array([[p.x, p.y, p.yaw] for p in poses], dtype=float).reshape(-1, 3)


def _stride(n: int, k: int) -> np.ndarray:
    return np.arange(n) if n <= k else np.linspace(0, n - 1, k).round().astype(np.intp)


class Mapper:
    def __init__(self, params: MappingParams, initial_pose: Pose2D,
                 scan_match: ScanMatchParams | None = None) -> None:
        self.p = p = params
        self.initial_pose = initial_pose
        shape, origin = grid_for(initial_pose, p.size_m, p.resolution_m)
        self.grid = LogOddsGrid(shape, p.resolution_m, origin, p.hit_logodds, p.miss_logodds, p.clamp_logodds,
                                p.clear_margin_m, p.clear_margin_frac)
        self.match_params = scan_match or ScanMatchParams()
        # the loop closure's match starts from a drifted pose: a coarse search over its radius
        self.loop_match_params = dataclasses.replace(
            self.match_params, search_xy_m=min(p.loop_radius_m, 0.6), search_yaw_rad=0.35,
            search_step_m=0.05, search_step_rad=0.03, search_points=90)
        self.map_from_odom: Pose2D | None = None
        self.pose = initial_pose
        self.keyframes: list[Keyframe] = []
        self.edges: list[Edge] = []
        self._matcher: ScanMatcher | None = None
        self._last_loop_kf = -10 ** 9
        self._job: _LoopJob | None = None
        self.loop_wait_ms_max = self.loop_wait_ms_total = 0.0
        self._travel = 0.0
        self._last_pose: Pose2D | None = None
        self._last_odom: Pose2D | None = None
        self._P = np.diag([1e-6, 1e-6, 1e-6])  # the pose's covariance (map frame): start is given
        self.counts = {"scans": 0, "matches_accepted": 0, "matches_rejected": 0, "loop_attempts": 0,
                       "loop_closures": 0, "keyframes_dropped": 0}
        self.reject_reasons: dict[str, int] = {}

    # the per-scan entry point -------------------------------------------------------------------
    def add_scan(self, hits_base: np.ndarray, free_base: np.ndarray, sensor_base, odom_pose: Pose2D) -> Pose2D:
        """One de-skewed scan (endpoints in base_link at the time of ``odom_pose``); returns the
        robot's pose in the map frame at that time."""
        hits_base = np.asarray(hits_base, dtype=float).reshape(-1, 2)
        free_base = np.asarray(free_base, dtype=float).reshape(-1, 2)
        self.counts["scans"] += 1
        if self.map_from_odom is None:
            self.map_from_odom = self.initial_pose.compose(odom_pose.inverse())
        pose = self.map_from_odom.compose(odom_pose)
        self._predict(odom_pose)
        if self._matcher is not None:
            res = self._matcher.match(hits_base, pose, self.p.match_prior_std_m, self.p.match_prior_std_rad)
            if res.ok:
                pose = self._fuse(pose, res.pose, res.cov)
                self.counts["matches_accepted"] += 1
            else:
                self.counts["matches_rejected"] += 1
                self.reject_reasons[res.reason] = self.reject_reasons.get(res.reason, 0) + 1
        self.map_from_odom = pose.compose(odom_pose.inverse())
        if self._last_pose is not None:
            self._travel += math.hypot(pose.x - self._last_pose.x, pose.y - self._last_pose.y)
        self._last_pose = pose
        self.pose = pose
        if self._wants_keyframe(pose):
            self._add_keyframe(pose, odom_pose, hits_base, free_base, np.asarray(sensor_base, dtype=float))
        return self.pose

    def _predict(self, odom_pose: Pose2D) -> None:
        """Grow the pose's covariance by the odometry increment since the last scan."""
        p = self.p
        if self._last_odom is not None:
            d = self._last_odom.inverse().compose(odom_pose)
            s_m = p.fuse_std_m + p.fuse_rel_std * math.hypot(d.x, d.y)
            s_r = p.fuse_std_rad + p.fuse_rel_std * abs(d.yaw)
            self._P = self._P + np.diag([s_m * s_m, s_m * s_m, s_r * s_r])
        self._last_odom = odom_pose

    def _fuse(self, predicted: Pose2D, matched: Pose2D, R: np.ndarray) -> Pose2D:
        """The odometry's prediction and the scan match combined by their covariances (one
        Kalman update on the pose): neither the match's noise nor the odometry's drift alone."""
        P = self._P
        innov = np.array([matched.x - predicted.x, matched.y - predicted.y,
                          math.remainder(matched.yaw - predicted.yaw, 2 * math.pi)])
        K = P @ np.linalg.inv(P + R)
        dx = K @ innov
        self._P = (np.eye(3) - K) @ P
        return Pose2D(predicted.x + dx[0], predicted.y + dx[1], predicted.yaw + dx[2])

    def pose_from_odom(self, odom_pose: Pose2D) -> Pose2D:
        """An odometry pose carried into the map frame by the current correction."""
        return odom_pose if self.map_from_odom is None else self.map_from_odom.compose(odom_pose)

    # keyframes --------------------------------------------------------------------------------
    def _wants_keyframe(self, pose: Pose2D) -> bool:
        if not self.keyframes:
            return True
        last = self.keyframes[-1].pose
        d = math.hypot(pose.x - last.x, pose.y - last.y)
        dyaw = abs(math.remainder(pose.yaw - last.yaw, 2 * math.pi))
        return d >= self.p.keyframe_dist_m or dyaw >= self.p.keyframe_yaw_rad

    def _add_keyframe(self, pose, odom, hits, free, sensor) -> None:
        p = self.p
        job = self._job
        if job is not None and len(self.keyframes) - job.k >= p.loop_apply_after:
            pose = self._apply_loop(job).compose(pose)
        if len(self.keyframes) >= p.max_keyframes:
            self.counts["keyframes_dropped"] += 1
            return
        k = len(self.keyframes)
        kf = Keyframe(k, pose, odom, hits[_stride(len(hits), p.keyframe_points)].copy(),
                      free[_stride(len(free), p.keyframe_points)].copy(), sensor.copy(), self._travel)
        if k:
            prev = self.keyframes[-1].pose
            z = relative(_pose_array([prev]), _pose_array([pose]))[0]
            d = math.hypot(z[0], z[1])
            s_m = p.odom_std_m + p.odom_rel_std * d
            s_r = p.odom_std_rad + p.odom_rel_std * abs(z[2])
            self.edges.append(Edge(k - 1, k, (float(z[0]), float(z[1]), float(z[2])), (s_m, s_m, s_r)))
        self.keyframes.append(kf)
        self._integrate(kf)
        if p.loop_closure:
            self._try_loop_closure(k)
        self._rebuild_matcher(k)

    def _integrate(self, kf: Keyframe, grid: LogOddsGrid | None = None, pose: Pose2D | None = None) -> None:
        pose = kf.pose if pose is None else pose
        (self.grid if grid is None else grid).integrate(
            pose.transform_points(kf.sensor_base[None, :])[0], pose.transform_points(kf.hits_base),
            pose.transform_points(kf.free_base), kf.index)

    def _rebuild_matcher(self, k: int) -> None:
        g, p = self.grid, self.p
        local = self._match_map(g, (g.logodds > p.match_logodds) & (g.last_hit >= k - p.local_window + 1))
        self._matcher = None if local is None else ScanMatcher(local, self.match_params)

    def _match_map(self, g: LogOddsGrid, mask: np.ndarray) -> OccupancyGrid | None:
        """The cells ``mask`` of grid ``g`` as a map to match against, cropped to them plus the
        likelihood field's reach (None when no cell is set)."""
        box = g.bbox(mask, int(math.ceil(self.match_params.field_max_m / g.resolution)) + 4)
        if box is None:
            return None
        y0, y1, x0, x1 = box
        return OccupancyGrid(mask[y0:y1, x0:x1], g.resolution,
                             Pose2D(g.origin_xy[0] + x0 * g.resolution, g.origin_xy[1] + y0 * g.resolution))

    def _blank_grid(self) -> LogOddsGrid:
        g = self.grid
        return LogOddsGrid(g.shape, g.resolution, g.origin_xy, g.hit, g.miss, g.clamp,
                           g.clear_margin_m, g.clear_margin_frac)

    # loop closure -----------------------------------------------------------------------------
    def _try_loop_closure(self, k: int) -> None:
        p = self.p
        if self._job is not None or k - self._last_loop_kf < p.loop_cooldown or k < p.loop_min_gap:
            return
        poses = _pose_array([kf.pose for kf in self.keyframes])
        travel = np.array([kf.travel_m for kf in self.keyframes])
        old = np.arange(k - p.loop_min_gap + 1)
        old = old[travel[k] - travel[old] >= p.loop_min_travel_m]
        if old.size == 0:
            return
        dist = np.hypot(poses[old, 0] - poses[k, 0], poses[old, 1] - poses[k, 1])
        near = dist <= p.loop_radius_m
        if not near.any():
            return
        j = int(old[near][np.argmin(dist[near])])
        self.counts["loop_attempts"] += 1
        limit = k - p.loop_min_gap
        members = list(range(max(j - p.loop_submap_window, 0), min(j + p.loop_submap_window, limit) + 1))
        job = self._job = _LoopJob(k, poses.copy())
        edges = list(self.edges)
        kfs = list(self.keyframes)  # their scans never change; their poses are job.poses
        if not p.loop_worker or p.loop_apply_after == 0:
            job.result = self._close_loop(j, k, members, job.poses, edges, kfs)
            if p.loop_apply_after == 0:
                self._apply_loop(job)
            return
        job.thread = threading.Thread(target=lambda: setattr(job, "result", self._close_loop(
            j, k, members, job.poses, edges, kfs)), name="loop-closure", daemon=True)
        job.thread.start()

    def _close_loop(self, j: int, k: int, members: list[int], poses: np.ndarray, edges: list[Edge],
                    kfs: list[Keyframe]) -> tuple[Edge, np.ndarray, LogOddsGrid] | None:
        """The worker's part: match keyframe ``k`` against the submap around ``j``, optimise the
        graph and rebuild the grid, all on the snapshot; None when the match is not good enough."""
        p = self.p
        submap = self._submap([kfs[i] for i in members], poses[members])
        if submap is None:
            return None
        cur = kfs[k]
        res = ScanMatcher(submap, self.loop_match_params).match(cur.hits_base, Pose2D(*poses[k]), 1.0, 1.0)
        if not res.ok or res.inlier_fraction < p.loop_min_inlier_fraction:
            return None
        near = [i for i in members if abs(i - j) <= p.loop_refine_window]
        pose = self._refine_loop(cur, [kfs[i] for i in near], poses[near], res.pose)
        z = relative(poses[[j]], _pose_array([pose]))[0]
        edge = Edge(j, k, (float(z[0]), float(z[1]), float(z[2])),
                    (p.loop_std_m, p.loop_std_m, p.loop_std_rad), loop=True)
        new = optimize(poses, edges + [edge])
        grid = self._blank_grid()
        for kf, row in zip(kfs, new, strict=True):
            self._integrate(kf, grid, Pose2D(float(row[0]), float(row[1]), float(row[2])))
        return edge, new, grid

    def _apply_loop(self, job: _LoopJob) -> Pose2D:
        """Install a finished loop closure; the correction it made to keyframe ``job.k`` (identity
        when the match was refused), which also moves everything since."""
        self._job = None
        if job.thread is not None:
            t0 = time.perf_counter()  # a statistic only: how long the cycle waited for the worker
            job.thread.join()
            wait_ms = (time.perf_counter() - t0) * 1e3
            self.loop_wait_ms_max = max(self.loop_wait_ms_max, wait_ms)
            self.loop_wait_ms_total += wait_ms
        if job.result is None:
            return Pose2D()
        edge, new, grid = job.result
        k = job.k
        corr = Pose2D(*new[k]).compose(Pose2D(*job.poses[k]).inverse())
        for kf in self.keyframes:
            kf.pose = Pose2D(*new[kf.index]) if kf.index <= k else corr.compose(kf.pose)
        self.edges.append(edge)
        self.grid = grid
        for kf in self.keyframes[k + 1:]:
            self._integrate(kf)
        if self.map_from_odom is not None:
            self.map_from_odom = corr.compose(self.map_from_odom)
        self.pose = corr.compose(self.pose)
        if self._last_pose is not None:
            self._last_pose = corr.compose(self._last_pose)
        self.counts["loop_closures"] += 1
        self._last_loop_kf = k
        self._rebuild_matcher(len(self.keyframes) - 1)
        return corr

    def close(self) -> Pose2D:
        """Wait for a loop closure in progress and install it (the map then holds it); the
        correction it made (identity when none)."""
        return self._apply_loop(self._job) if self._job is not None else Pose2D()

    def _refine_loop(self, cur: Keyframe, kfs: list[Keyframe], poses: np.ndarray, matched: Pose2D) -> Pose2D:
        """The loop match refined off the grid: keyframe ``cur``'s endpoints aligned point to line
        on the raw endpoints of ``kfs`` at ``poses`` (:mod:`robotnav.mapping.icp`): the old
        keyframe and its nearest neighbours only, since the edge is to the old keyframe and the
        others' pose errors would blur it. The grid's match can still settle a cell off where a
        wall's cells are two thick; the raw points have no cells. The grid's pose is kept when the refinement finds too few lines, leaves
        a direction unpinned, or moves farther than ``loop_refine_max_m`` / ``_rad``."""
        p = self.p
        if not p.loop_refine:
            return matched
        pts = np.concatenate([Pose2D(*row).transform_points(kf.hits_base) for kf, row in zip(kfs, poses, strict=True)])
        if len(pts) < 10:
            return matched
        refined, used = icp.align(cur.hits_base, icp.PointSet(pts), matched, max_pair_m=p.loop_refine_pair_m)
        if not used or math.hypot(refined.x - matched.x, refined.y - matched.y) > p.loop_refine_max_m or \
                abs(math.remainder(refined.yaw - matched.yaw, 2 * math.pi)) > p.loop_refine_max_rad:
            return matched
        return refined

    def _submap(self, kfs: list[Keyframe], poses: np.ndarray) -> OccupancyGrid | None:
        """Keyframes ``kfs`` at ``poses`` (rows x, y, yaw) integrated as the front end's local map
        is (log-odds with free-space clearing, the cells above ``match_logodds``), so that a loop
        edge and the sequential edges measure against the same kind of wall. A raster of their
        raw endpoints instead makes walls as thick as the range noise (2-3 cells at 3 m); the
        matcher, which puts the surface half a cell from an occupied cell, then settles on
        either face of that thick wall: loop edges off by one cell in x and y, 5-7 cm."""
        grid = self._blank_grid()
        for kf, row in zip(kfs, poses, strict=True):
            self._integrate(kf, grid, Pose2D(float(row[0]), float(row[1]), float(row[2])))
        return self._match_map(grid, grid.logodds > self.p.match_logodds)

    # results ----------------------------------------------------------------------------------
    def known_mask(self) -> np.ndarray:
        lo = self.grid.logodds
        return (lo > self.p.occupied_logodds) | (lo < self.p.free_logodds)

    def stats(self) -> MapperStats:
        c = self.counts
        return MapperStats(c["scans"], len(self.keyframes), c["loop_closures"], c["loop_attempts"],
                           c["matches_accepted"], c["matches_rejected"],
                           float(self.known_mask().sum()) * self.grid.cell_area_m2(), self.pose, self._travel)

    def occupancy_grid(self, name: str = "", margin_cells: int = 4) -> OccupancyGrid:
        """The map as built (trinary at the map_server thresholds), cropped to what was observed."""
        return self.grid.occupancy(self.p.occupied_logodds, self.p.free_logodds,
                                   crop_margin_cells=margin_cells, name=name)

    def costmap(self, extra_xy: np.ndarray, margin_m: float = 1.0) -> OccupancyGrid:
        """The map so far for planning: occupied cells only (unknown is free to drive into),
        cropped to the observed cells and ``extra_xy`` (the robot, its goals) plus a margin."""
        g = self.grid
        occ = g.logodds > self.p.occupied_logodds
        seen = g.observed().copy()
        extra = np.asarray(extra_xy, dtype=float).reshape(-1, 2)
        if len(extra):
            idx = g._cells(extra)
            seen.reshape(-1)[idx[idx >= 0]] = True
        box = g.bbox(seen, int(math.ceil(margin_m / g.resolution)))
        y0, y1, x0, x1 = box if box is not None else (0, g.shape[0], 0, g.shape[1])
        return OccupancyGrid(occ[y0:y1, x0:x1], g.resolution,
                             Pose2D(g.origin_xy[0] + x0 * g.resolution, g.origin_xy[1] + y0 * g.resolution),
                             unknown_is_occupied=False, name="mapping")
