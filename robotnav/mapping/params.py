"""Parameters of the mapper (grid, log-odds, keyframes, scan matching, loop closure)."""

from __future__ import annotations

import dataclasses
import math

from robotnav.core.configschema import Invalid, param


@dataclasses.dataclass(frozen=True)
class MappingParams:
    # the grid being built: a square of side size_m centred on the initial pose
    resolution_m: float = param(0.05, gt=0.0, le=0.5)
    size_m: float = param(24.0, gt=1.0, le=200.0, doc="side of the square grid allocated for the map")
    # log-odds of one observation (inverse sensor model); clamp keeps the map able to change
    hit_logodds: float = param(0.85, gt=0.0, doc="added to a cell a beam ends in (p 0.70)")
    miss_logodds: float = param(-0.4, lt=0.0, doc="added to a cell a beam passes through (p 0.40)")
    clamp_logodds: float = param(4.0, gt=0.0)
    occupied_thresh: float = param(0.65, gt=0.5, lt=1.0, doc="map_server occupied threshold")
    free_thresh: float = param(0.196, gt=0.0, lt=0.5, doc="map_server free threshold")
    clear_margin_m: float = param(0.0, ge=0.0, doc="a return's last stretch is not cleared: this ...")
    clear_margin_frac: float = param(0.0, ge=0.0, doc="... plus this fraction of its range (range noise)")
    free_clear_m: float = param(4.0, ge=0.0, doc="a beam with no return clears free space this far")
    # keyframes: scans integrated into the map and kept for loop closure
    keyframe_dist_m: float = param(0.25, gt=0.0)
    keyframe_yaw_rad: float = param(0.35, gt=0.0)
    keyframe_points: int = param(360, ge=20, doc="beam endpoints kept per keyframe")
    max_keyframes: int = param(5000, ge=10, doc="a bound on memory: mapping stops adding beyond it")
    # scan-to-map matching (front end): against the cells hit by the last local_window keyframes
    local_window: int = param(40, ge=2, doc="keyframes whose hits make the front end's local map")
    match_logodds: float = param(3.0, gt=0.0, doc="cells above this make the front end's map (a cell "
                                 "hit once by a noisy short reading does not)")
    match_prior_std_m: float = param(0.05, gt=0.0)
    match_prior_std_rad: float = param(0.05, gt=0.0)
    fuse_std_m: float = param(0.002, gt=0.0, doc="odometry noise per scan, fused with the match")
    fuse_std_rad: float = param(0.002, gt=0.0)
    fuse_rel_std: float = param(0.03, ge=0.0, doc="... plus this fraction of the increment")
    # loop closure
    loop_closure: bool = True
    loop_min_gap: int = param(25, ge=2, doc="keyframes between two ends of a loop, at least")
    loop_min_travel_m: float = param(4.0, ge=0.0, doc="distance driven between them, at least")
    loop_radius_m: float = param(1.5, gt=0.0, doc="search old keyframes this close to the current one")
    loop_submap_window: int = param(8, ge=1, doc="keyframes either side of the old one in its submap")
    loop_min_inlier_fraction: float = param(0.6, gt=0.0, le=1.0)
    loop_cooldown: int = param(2, ge=0, doc="keyframes after a closure before the next attempt")
    loop_worker: bool = param(True, doc="compute a loop closure on a worker thread, off the control cycle")
    loop_apply_after: int = param(1, ge=0, doc="keyframes after the attempt at which its result is applied "
                                  "(waiting for the worker if need be: deterministic); 0 = at once, inline")
    loop_refine: bool = param(True, doc="refine a loop match point to line on the submap's raw endpoints")
    loop_refine_window: int = param(2, ge=0, doc="... of the keyframes this close in sequence to the old one ...")
    loop_refine_pair_m: float = param(0.1, gt=0.0, doc="... pairing points this close ...")
    loop_refine_max_m: float = param(0.1, gt=0.0, doc="... and keeping the grid's match if it moves farther ...")
    loop_refine_max_rad: float = param(0.05, gt=0.0, doc="... or turns more than this")
    loop_std_m: float = param(0.03, gt=0.0)
    loop_std_rad: float = param(0.01, gt=0.0)
    odom_std_m: float = param(0.02, gt=0.0, doc="sequential edge: std per edge plus odom_rel_std x dist")
    odom_std_rad: float = param(0.01, gt=0.0)
    odom_rel_std: float = param(0.05, ge=0.0)

    def check(self) -> None:
        if self.free_thresh >= self.occupied_thresh:
            raise Invalid("free_thresh", f"a number < occupied_thresh ({self.occupied_thresh:g})",
                          self.free_thresh)

    @property
    def occupied_logodds(self) -> float:
        return math.log(self.occupied_thresh / (1.0 - self.occupied_thresh))

    @property
    def free_logodds(self) -> float:
        return math.log(self.free_thresh / (1.0 - self.free_thresh))
