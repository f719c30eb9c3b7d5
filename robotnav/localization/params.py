"""Configuration of localisation (section ``localization``).

Every noise, gate and health setting of the EKF and the scan matcher lives here, with its unit in
its name. Standard deviations are 1-sigma. Process noise is a white random acceleration: the
velocity variance grows by ``std**2 * dt`` per prediction.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

from robotnav.core.configschema import Invalid, param

# The coarse recovery search is exhaustive: its cost is poses x beams distance-field lookups.
# The default 11 x 11 x 13 poses x 60 beams = 94 380 take a few ms; 2 M (~20x) bound a search
# (and its ~40 bytes per lookup of temporary arrays) to well under a second on the Pi.
MAX_SEARCH_LOOKUPS = 2_000_000
DEFAULT_SEARCH_LOOKUPS = 11 * 11 * 13 * 60

_IDENTITY9 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


@dataclasses.dataclass(frozen=True)
class ScanMatchParams:
    """Gauss-Newton alignment of scan endpoints to the static map's distance field."""

    max_points: int = param(720, ge=10, le=8192, doc="beams kept (evenly strided) per scan")
    max_iterations: int = param(12, ge=1, le=100)
    loss: Literal["cauchy", "huber"] = "cauchy"  # Cauchy's influence fades for far outliers
    robust_scale_m: float = param(0.03, gt=0, le=5.0, doc="final scale of the robust loss on point residuals")
    initial_scale_m: float = param(0.25, gt=0, le=5.0, doc="robust scale at the first iteration, halved each one")
    outlier_m: float = param(0.4, gt=0, le=10.0, doc="points farther than this from the map get no weight")
    field_max_m: float = param(0.6, gt=0, le=10.0, doc="distance field clamp (points beyond it carry no gradient)")
    surface_offset_cells: float = param(0.5, ge=0, le=1,
                                        doc="the map surface lies this many cells from an occupied cell centre")
    converge_m: float = param(1e-4, gt=0, le=1.0, doc="stop when a step moves less than this (and converge_rad)")
    converge_rad: float = param(1e-4, gt=0, le=1.0)
    inlier_m: float = param(0.08, gt=0, le=10.0, doc="a point within this of the surface is an inlier")
    min_inliers: int = param(40, ge=3, le=8192)
    min_inlier_fraction: float = param(0.4, ge=0, le=1)
    max_rms_m: float = param(0.04, gt=0, le=5.0, doc="reject if the inliers' RMS residual exceeds this")
    min_information: float = param(20.0, gt=0, le=1e6,
                                   doc="reject if the smallest eigenvalue of J^T W J (about the number "
                                       "of points that pin the weakest direction) is below this")
    cov_scale: float = param(10.0, ge=1, le=1e4, doc="inflates the fit covariance (residuals are correlated)")
    min_std_m: float = param(0.01, gt=0, le=5.0, doc="floor of the match's position std")
    min_std_rad: float = param(0.005, gt=0, le=3.2, doc="floor of the match's yaw std")
    deskew: bool = True  # undo the robot's motion during the revolution with the EKF's twist
    # recovery: a coarse exhaustive search before Gauss-Newton when the prior is very uncertain
    # (lost, or a rough initial pose given with a large initial_std). Gauss-Newton alone, with its
    # widening robust scale, already recovers 0.3 m / 10 deg; the search costs ~10x a match.
    search_when_std_m: float = param(0.2, gt=0, le=100.0, doc="prior position std above which the search runs")
    search_when_std_rad: float = param(0.15, gt=0, le=10.0, doc="... or prior yaw std above this")
    search_xy_m: float = param(0.5, gt=0, le=5.0, doc="coarse search half-width in x and y")
    search_yaw_rad: float = param(0.3, gt=0, le=3.1416, doc="coarse search half-width in yaw")
    search_step_m: float = param(0.1, ge=0.005, le=1.0)
    search_step_rad: float = param(0.05, ge=0.002, le=1.0)
    search_points: int = param(60, ge=10, le=2000, doc="beams used by the coarse search")
    relocalize_after: int = param(5, ge=0, le=10000,
                                  doc="after this many consecutive good but gated matches, trust the "
                                      "map (inflate the covariance and fuse); 0 = never")

    def search_lookups(self) -> int:
        """Distance-field lookups of one coarse search: poses x beams."""
        n_xy = int(2 * self.search_xy_m / self.search_step_m + 1e-9) + 1
        n_th = int(2 * self.search_yaw_rad / self.search_step_rad + 1e-9) + 1
        return n_xy * n_xy * n_th * self.search_points

    def check(self) -> None:
        n = self.search_lookups()
        if n > MAX_SEARCH_LOOKUPS:
            raise Invalid("search_step_m", f"a coarse search of at most {MAX_SEARCH_LOOKUPS} lookups "
                          "((2 search_xy_m / search_step_m + 1)^2 x (2 search_yaw_rad / search_step_rad + 1) "
                          "x search_points)", f"{n} lookups, ~{n / DEFAULT_SEARCH_LOOKUPS:.0f}x the default's "
                          f"time and ~{n * 40 / 1e6:.0f} MB")
        if self.inlier_m > self.outlier_m:
            raise Invalid("inlier_m", f"a number <= outlier_m ({self.outlier_m:g})", self.inlier_m)
        if self.outlier_m > self.field_max_m:
            raise Invalid("outlier_m", f"a number <= field_max_m ({self.field_max_m:g})", self.outlier_m)


@dataclasses.dataclass(frozen=True)
class MagnetometerParams:
    """Magnetometer yaw. Applied only with ``use_magnetometer`` and a calibration (hard iron set)."""

    hard_iron_T: tuple[float, float, float] | None = None  # None = not calibrated
    soft_iron: tuple[float, ...] = param(_IDENTITY9, doc="3x3 row-major correction, applied after "
                                                        "subtracting hard iron (the inverse of the "
                                                        "sensor's distortion)")
    map_north_rad: float = param(0.0, doc="direction of magnetic north in the map frame (CCW from x)")
    field_norm_T: float | None = param(None, gt=0, le=1e-3, doc="calibrated field strength; None = not checked")
    max_norm_deviation: float = param(0.25, gt=0, le=10.0, doc="reject a sample whose norm is off by this fraction")
    yaw_std_rad: float = param(0.05, gt=0, le=10.0)

    def check(self) -> None:
        if len(self.soft_iron) != 9:
            raise Invalid("soft_iron", "a list of 9 numbers (3x3, row-major)", list(self.soft_iron))

    @property
    def calibrated(self) -> bool:
        return self.hard_iron_T is not None


@dataclasses.dataclass(frozen=True)
class GlobalLocParams:
    """Global localisation (section ``localization.global_localization``): see
    :mod:`robotnav.localization.global_loc`."""

    step_m: float = param(0.2, gt=0.0, doc="lattice of candidate positions")
    yaw_step_rad: float = param(math.radians(3.0), gt=0.0)
    min_clearance_m: float = param(0.15, ge=0.0, doc="candidates only where the robot could stand")
    search_points: int = param(72, ge=10, doc="scan endpoints used by the coarse search")
    max_range_m: float = param(8.0, gt=0.0, doc="endpoints beyond this are not used by the search")
    cost_cap_m: float = param(0.3, gt=0.0, doc="a point's cost is capped at this distance")
    hypotheses: int = param(12, ge=1, doc="distinct candidates refined and tracked")
    distinct_m: float = param(0.5, gt=0.0, doc="two candidates closer than this (and distinct_rad) are one")
    distinct_rad: float = param(0.35, gt=0.0)
    fit_sigma_m: float = param(0.04, gt=0.0, doc="a point's fit is exp(-(d / fit_sigma)^2 / 2)")
    refine_xy_m: float = param(0.15, ge=0.0, doc="a candidate is refined by a search this wide (the "
                               "lattice's half diagonal) before Gauss-Newton ...")
    refine_step_m: float = param(0.05, gt=0.0, doc="... in steps of this ...")
    refine_yaw_rad: float = param(0.04, ge=0.0, doc="... and this wide in yaw ...")
    refine_step_rad: float = param(0.02, gt=0.0, doc="... in steps of this")
    beam_tol_m: float = param(0.05, gt=0.0, doc="a beam agrees with the map if it stops within this ...")
    beam_tol_rel: float = param(0.03, ge=0.0, doc="... plus this fraction of its range of where the map says")
    min_fit: float = param(0.6, gt=0.0, le=1.0, doc="mean fit a converged pose needs")
    max_contradicted: float = param(0.1, gt=0.0, le=1.0, doc="a converged pose's beams contradict the map "
                                    "(pass through a wall, or stop where it is free) at most this often")
    ambiguity_margin: float = param(0.08, gt=0.0, doc="a rival within this fit of the best is a tie ...")
    prune_margin: float = param(0.2, gt=0.0, doc="hypotheses this far below the best are dropped")
    min_scans: int = param(5, ge=1)
    paired_min_scans: int = param(20, ge=3, doc="... unless, over this many scans at least, ...")
    paired_min_margin: float = param(0.01, gt=0.0, doc="... it fits worse by this on average ...")
    paired_min_contradicted: float = param(0.001, gt=0.0, doc="... or this fraction more of its beams "
                                           "contradict the map (0.001: 0.7 of 720 beams, 0.36 deg a scan) ...")
    paired_t: float = param(6.0, gt=0.0, doc="... at this many standard errors (paired over the scans)")
    max_scans: int = param(150, ge=1, doc="15 s at 10 Hz: then ambiguous or failed")
    # the robot's part (robotnav.runtime.global_localisation)
    spin_wz_radps: float = param(0.5, gt=0.0, le=3.0, doc="the robot turns in place at this rate while localising")
    time_limit_s: float = param(20.0, gt=0.0, le=600.0, doc="not converged by then: failed")
    start_when_unknown: bool = param(True, doc="robotnav serve with no known pose starts the search by itself")


@dataclasses.dataclass(frozen=True)
class LocalizationParams:
    scan_matching: bool = True
    use_magnetometer: bool = False  # off indoors; applied only once calibrated
    # measurement noise
    odom_std_vx_mps: float = param(0.02, gt=0, le=10.0)
    odom_std_vy_mps: float = param(0.02, gt=0, le=10.0)
    odom_std_wz_radps: float = param(0.05, gt=0, le=10.0)
    odom_rel_std: float = param(0.05, ge=0, le=10.0, doc="extra odometry std per unit of measured speed (slip)")
    gyro_z_std_radps: float = param(0.01, gt=0, le=10.0)
    gyro_batch_s: float = param(0.05, ge=0, le=0.2,
                                doc="gyro samples are fused as the mean rate of groups spanning at most "
                                    "this (the first after each odometry twist alone); 0 = each on its own")
    standstill_s: float = param(0.2, ge=0, le=60.0, doc="no encoder count for this long: fuse a zero twist "
                                               "bounded by one count per wheel (0 = off)")
    # process noise (white random acceleration; bias random walk)
    accel_std_mps2: float = param(1.0, gt=0, le=100.0)
    alpha_std_radps2: float = param(3.0, gt=0, le=1000.0)
    gyro_bias_walk_radps: float = param(1e-4, ge=0, le=1.0, doc="bias random walk per sqrt(s)")
    pose_walk_m: float = param(1e-3, ge=0, le=10.0, doc="extra position random walk per sqrt(s)")
    yaw_walk_rad: float = param(1e-3, ge=0, le=10.0, doc="extra yaw random walk per sqrt(s)")
    estimate_gyro_bias: bool = True
    # initial uncertainty (also after reset)
    initial_std_m: float = param(0.1, gt=0, le=1000.0)
    initial_std_rad: float = param(0.1, gt=0, le=10.0)
    initial_gyro_bias_std_radps: float = param(0.05, gt=0, le=10.0)
    # gating
    gating: bool = True
    gate_probability: float = param(0.999, gt=0.5, lt=1, doc="chi-square quantile of the Mahalanobis gate")
    gate_force_after: int = param(10, ge=0, le=10000,
                                  doc="odometry/gyro: fuse after this many consecutive gated samples "
                                      "(the state, not the sensor, is wrong); 0 = never")
    max_speed_mps: float = param(3.0, gt=0, le=20.0, doc="odometry beyond this is implausible (rejected)")
    max_yaw_rate_radps: float = param(20.0, gt=0, le=100.0, doc="odometry/gyro yaw rate beyond this is implausible")
    # timing
    history_s: float = param(0.5, gt=0, le=10.0, doc="out-of-order window: older measurements are dropped")
    max_time_jump_s: float = param(2.0, gt=0, le=600.0,
                                   doc="a stamp this far ahead of the filter is rejected unless 3 agree")
    max_odom_interval_s: float = param(0.5, gt=0, le=10.0, doc="encoder deltas over a longer gap are not fused")
    # health
    odom_timeout_s: float = param(0.5, gt=0, le=60.0)
    scan_match_timeout_s: float = param(10.0, gt=0, le=3600.0)
    max_position_std_m: float = param(0.3, gt=0, le=1000.0)
    max_yaw_std_rad: float = param(0.3, gt=0, le=10.0)
    encoder_wrap_counts: int = param(0, ge=0, le=1 << 62, doc="counter modulus (e.g. 65536); 0 = never wraps")
    scan_match: ScanMatchParams = dataclasses.field(default_factory=ScanMatchParams)
    magnetometer: MagnetometerParams = dataclasses.field(default_factory=MagnetometerParams)
    global_localization: GlobalLocParams = dataclasses.field(default_factory=GlobalLocParams)

    def check(self) -> None:
        # the robot would start (and stay, without scan matching) unhealthy otherwise
        if self.max_position_std_m <= self.initial_std_m:
            raise Invalid("max_position_std_m", f"a number > initial_std_m ({self.initial_std_m:g})",
                          self.max_position_std_m)
        if self.max_yaw_std_rad <= self.initial_std_rad:
            raise Invalid("max_yaw_std_rad", f"a number > initial_std_rad ({self.initial_std_rad:g})",
                          self.max_yaw_std_rad)
