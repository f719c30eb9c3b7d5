"""Wheel radius, rotation lever (lx + ly) and strafing slip from runs compared with a reference.

A run is what the encoders say the body moved, with the believed radius and lever (forward
kinematics of the wheel-angle differences: ``enc = (dx, dy, dyaw)`` in the body frame at the
start), and what really happened: the start and end poses from scan matching against the map
(at rest), or a travelled distance the user measured. Mecanum (and differential) kinematics is
linear in the wheel radius and, for rotation, inverse in the lever, so:

* straight runs (forward and back): ``r = r_believed * |true displacement| / |encoder displacement|``;
* spins: the true turn is the encoder turn plus the wrapped difference to the scan-matched turn,
  and ``lever = lever_believed * (r / r_believed) * encoder turn / true turn``;
* strafes: ``slip = 1 - |true| / |encoder with the estimated radius|`` (rollers slip sideways).

A run's uncertainty is the matcher's covariance of the two poses; the estimate is the weighted
mean over runs and its std the larger of the propagated one and the spread between runs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from robotnav.calibration.errors import CalibrationFailed


@dataclasses.dataclass(frozen=True)
class Run:
    kind: str                 # "straight", "spin" or "strafe"
    enc: tuple[float, float, float]   # encoder body displacement (believed radius and lever)
    start: tuple[float, float, float]  # map pose at the start (x, y, yaw)
    end: tuple[float, float, float]
    pos_std_m: float          # std of each position coordinate of a matched pose
    yaw_std_rad: float


@dataclasses.dataclass(frozen=True)
class OdometryEstimate:
    wheel_radius_m: float
    wheel_radius_m_std: float
    lever_m: float | None
    lever_m_std: float | None
    strafe_slip: float | None
    strafe_slip_std: float | None
    ratios: dict[str, list[float]]


def _mean_std(vals: list[float], stds: list[float]) -> tuple[float, float]:
    v, s = np.array(vals), np.maximum(np.array(stds), 1e-12)
    w = 1.0 / s ** 2
    mean = float(np.sum(w * v) / np.sum(w))
    prop = float(1.0 / math.sqrt(np.sum(w)))
    spread = float(np.std(v, ddof=1) / math.sqrt(len(v))) if len(v) > 1 else 0.0
    return mean, max(prop, spread)


def _displacement(run: Run) -> float:
    return math.hypot(run.end[0] - run.start[0], run.end[1] - run.start[1])


def radius_ratio(run: Run) -> tuple[float, float]:
    """True over encoder distance of one straight (or strafe) run, and its std."""
    d_enc = math.hypot(run.enc[0], run.enc[1])
    if d_enc < 0.05:
        raise CalibrationFailed(f"odometry: a {run.kind} run of {d_enc:.3f} m by the encoders (0.05 m needed)")
    return _displacement(run) / d_enc, math.sqrt(2.0) * run.pos_std_m / d_enc


def true_turn(run: Run) -> float:
    """The scan-matched turn, unwrapped near the encoders' (within half a turn of it)."""
    matched = run.end[2] - run.start[2]
    return run.enc[2] + math.remainder(matched - run.enc[2], 2.0 * math.pi)


def estimate(runs: list[Run], believed_radius_m: float, believed_lever_m: float) -> OdometryEstimate:
    straight = [radius_ratio(r) for r in runs if r.kind == "straight"]
    if not straight:
        raise CalibrationFailed("odometry: no straight run to measure the wheel radius")
    k, k_std = _mean_std([a for a, _ in straight], [b for _, b in straight])
    radius, radius_std = believed_radius_m * k, believed_radius_m * k_std
    ratios: dict[str, list[float]] = {"straight": [a for a, _ in straight]}
    lever = lever_std = None
    spins = []
    for r in runs:
        if r.kind == "spin":
            if abs(r.enc[2]) < math.pi / 2:
                raise CalibrationFailed(f"odometry: a spin of {math.degrees(r.enc[2]):.0f} degrees (90 needed)")
            turn = true_turn(r)
            spins.append((r.enc[2] / turn, math.sqrt(2.0) * r.yaw_std_rad / abs(turn)))
    if spins:
        q, q_std = _mean_std([a for a, _ in spins], [b for _, b in spins])
        ratios["spin"] = [a for a, _ in spins]
        lever = believed_lever_m * k * q
        lever_std = believed_lever_m * math.hypot(k * q_std, q * k_std)
    slip = slip_std = None
    strafes = [radius_ratio(r) for r in runs if r.kind == "strafe"]
    if strafes:
        s, s_std = _mean_std([a for a, _ in strafes], [b for _, b in strafes])
        ratios["strafe"] = [a for a, _ in strafes]
        slip = 1.0 - s / k
        slip_std = math.hypot(s_std / k, s * k_std / k ** 2)
    return OdometryEstimate(radius, radius_std, lever, lever_std, slip, slip_std, ratios)


def radius_from_measured(enc_distance_m: float, measured_m: float, believed_radius_m: float,
                         measured_std_m: float = 0.005) -> tuple[float, float]:
    """The wheel radius from one straight run whose true length the user measured."""
    if enc_distance_m < 0.05 or not measured_m > 0:
        raise CalibrationFailed(f"odometry: a run of {enc_distance_m:.3f} m by the encoders, "
                                f"measured {measured_m:g} m: both must be over 0.05 m")
    k = measured_m / enc_distance_m
    return believed_radius_m * k, believed_radius_m * measured_std_m / enc_distance_m
