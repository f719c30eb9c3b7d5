"""Configuration of perception (section ``perception``)."""

from __future__ import annotations

import dataclasses

from robotnav.core.configschema import Invalid, param

# The local layer is updated every cycle, cell by cell (decay, clearing along beams): 1000 cells a
# side (1 M cells, 8 MB a float array) is ~70x the default 120 x 120.
MAX_LAYER_CELLS_PER_SIDE = 1000


@dataclasses.dataclass(frozen=True)
class PerceptionParams:
    # local obstacle layer ------------------------------------------------------------------------
    local_size_m: float = param(6.0, ge=0.5, le=50.0, doc="side of the rolling local obstacle layer")
    local_resolution_m: float = param(0.05, ge=0.005, le=1.0)
    hit_log_odds: float = param(0.85, gt=0, le=20, doc="added to a cell holding a beam endpoint")
    miss_log_odds: float = param(0.5, gt=0, le=20, doc="taken from a cell a beam passed through")
    occupied_log_odds: float = param(0.6, gt=0, le=50, doc="a cell is an obstacle above this")
    max_log_odds: float = param(2.0, gt=0, le=50, doc="clamp: bounds how many misses clear a cell")
    unseen_decay_s: float = param(10.0, ge=0, le=3600, doc="time constant pulling every cell back to "
                                  "free (0: off); forgets marks that are never seen again")
    clear_margin_m: float = param(0.10, ge=0, le=2.0, doc="beams clear free space up to this short of "
                                  "their endpoint")
    max_beam_gap_deg: float = param(1.5, gt=0, le=45, doc="cells farther than this in bearing from "
                                    "every valid beam are not cleared")
    layer_ignore_within_m: float = param(0.08, ge=0, le=2.0, doc="endpoints this close to a mapped "
                                         "obstacle are the map's, not the layer's ...")
    layer_ignore_per_m: float = param(0.03, ge=0, le=1.0, doc="... plus this per metre of range (range "
                                      "noise: 3 sigma of a 1 % lidar)")
    # dynamic obstacles -----------------------------------------------------------------------------
    dynamic_threshold_m: float = param(0.15, gt=0, le=5.0, doc="points farther than this from the map are unexplained")
    dynamic_threshold_per_m: float = param(0.01, ge=0, le=1.0, doc="the threshold grows by this per metre "
                                           "of range")
    heading_tolerance_deg: float = param(3.0, ge=0, lt=45, doc="a point is also explained if "
                                         "turning it this much about the sensor puts it on the map")
    tracking_range_m: float = param(8.0, gt=0, le=100.0, doc="points beyond this range are not clustered")
    cluster_link_m: float = param(0.15, ge=0.005, le=5.0, doc="points closer than this always join one "
                                  "cluster (and points farther than about twice this never do)")
    min_cluster_points: int = param(3, ge=1, le=1000)
    max_cluster_radius_m: float = param(0.6, gt=0, le=10.0, doc="bigger clusters are structure, not tracked")
    # tracking ----------------------------------------------------------------------------------
    measurement_std_m: float = param(0.03, gt=0, le=5.0, doc="cluster centre noise (Kalman R)")
    measurement_std_per_m: float = param(0.005, ge=0, le=1.0, doc="plus this per metre of range (heading "
                                         "error of the pose estimate moves far clusters more)")
    accel_std_mps2: float = param(1.0, gt=0, le=100.0, doc="constant-velocity model process noise")
    initial_speed_std_mps: float = param(1.0, gt=0, le=50.0, doc="velocity uncertainty of a new track")
    gate_chi2: float = param(9.21, gt=0, le=1000, doc="Mahalanobis gate (2 dof; 9.21 = 99 %)")
    gate_max_m: float = param(0.8, gt=0, le=20.0, doc="and never farther than this")
    maneuver_speed_change_std_mps: float = param(1.5, gt=0, le=50.0, doc="a track and a cluster left over "
                                                 "by the gate are tried again allowing a sudden "
                                                 "velocity change of about this much since the "
                                                 "track's last update (a person turning round); "
                                                 "a match re-estimates the velocity")
    maneuver_prior: float = param(0.05, gt=0, lt=1, doc="prior probability of such a velocity "
                                  "change at an update, against which its likelihood is weighed")
    reversal_prior: float = param(0.1, ge=0, lt=1, doc="prior probability that the velocity turned "
                                  "round (v to about -v) at an update, a maneuver hypothesis of its own "
                                  "(0: not tried)")
    reversal_speed_std_mps: float = param(0.08, gt=0, le=10.0, doc="per axis, how much the speed after "
                                          "a reversal may differ from the speed before")
    clipped_extra_std_m: float = param(0.25, ge=0, le=5.0, doc="a cluster partly hidden behind something "
                                       "closer: centre noise added across the line of sight ...")
    clipped_extra_radial_std_m: float = param(0.10, ge=0, le=5.0, doc="... and along it")
    confirm_hits: int = param(4, ge=1, le=1000, doc="tentative -> confirmed after this many hits")
    tentative_max_misses: int = param(1, ge=1, le=1000, doc="a tentative track is deleted after this many misses in a row")
    delete_misses: int = param(5, ge=1, le=1000, doc="a confirmed track is deleted after this many misses in a row")
    moving_speed_mps: float = param(0.15, gt=0, le=20.0, doc="a confirmed track is moving when its speed "
                                    "exceeds this ...")
    moving_window_s: float = param(1.0, gt=0, le=60.0, doc="... and over its last updates (at most this "
                                   "long ago) it got at least that fast on average away from "
                                   "one of them ...")
    moving_min_displacement_m: float = param(0.25, ge=0, le=20.0, doc="... and at least this far ...")
    moving_min_displacement_per_radius: float = param(1.0, ge=0, le=10.0, doc="... and at least this "
                                                      "many times its largest radius of the window "
                                                      "(what the lidar sees of a standing box shifts "
                                                      "by about that as the robot passes it)")
    radius_smoothing: float = param(0.3, gt=0, le=1, doc="weight of a new radius estimate")

    def check(self) -> None:
        if self.maneuver_prior + self.reversal_prior >= 1.0:
            raise Invalid("reversal_prior", f"a number < 1 - maneuver_prior "
                          f"({1.0 - self.maneuver_prior:g})", self.reversal_prior)
        if self.local_resolution_m * 4 > self.local_size_m:
            raise Invalid("local_resolution_m", f"a number <= local_size_m / 4 ({self.local_size_m / 4:g})",
                          self.local_resolution_m)
        side = round(self.local_size_m / self.local_resolution_m)
        if side > MAX_LAYER_CELLS_PER_SIDE:
            raise Invalid("local_resolution_m",
                          f"a number >= local_size_m / {MAX_LAYER_CELLS_PER_SIDE} "
                          f"({self.local_size_m / MAX_LAYER_CELLS_PER_SIDE:g}): the layer is updated "
                          f"every cycle", f"{self.local_resolution_m:g}: a layer of {side} x {side} cells, "
                          f"{side * side * 8 / 1e6:.0f} MB an array")
        if self.occupied_log_odds >= self.max_log_odds:
            raise Invalid("occupied_log_odds", f"a number < max_log_odds ({self.max_log_odds:g})",
                          self.occupied_log_odds)
