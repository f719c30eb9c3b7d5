"""The three calibration procedures: what the robot does, and what is estimated from it.

Each takes a :class:`~robotnav.runtime.calibration_session.Session`, the command's arguments and
the initial pose, and returns a result that prints itself, gives its calibration-file section
and its JSON. The estimation is :mod:`robotnav.calibration` (pure numpy).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any, Callable

import numpy as np

from robotnav.calibration import imu as imu_fit
from robotnav.calibration import lidar_mount, odometry
from robotnav.calibration.errors import CalibrationFailed
from robotnav.core.errors import UsageError
from robotnav.core.types import Pose2D
from robotnav.maps.grid import OccupancyGrid
from robotnav.runtime.calibration_session import Matched, Session


def empty_room(side_m: float = 8.0, resolution: float = 0.05) -> OccupancyGrid:
    """A walled, empty room centred on the origin: the simulated world of a tool without a map."""
    n = int(round(side_m / resolution))
    occ = np.zeros((n, n), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return OccupancyGrid(occ, resolution, Pose2D(-side_m / 2, -side_m / 2, 0.0), name="empty room")


def raw_imu(imu) -> None:
    """Have the IMU driver hand out uncorrected samples (the tool measures the sensor itself)."""
    if hasattr(imu, "calibration"):
        from drivers.imu.calibration import NO_CALIBRATION

        imu.calibration = NO_CALIBRATION


def _pm(v: float | None, s: float | None, fmt: str = ".5g", scale: float = 1.0) -> str:
    if v is None:
        return "not observable"
    txt = format(v * scale, fmt)
    return txt + ("" if s is None else f" ± {format(s * scale, '.2g')}")


@dataclasses.dataclass
class Result:
    tool: str
    values: dict[str, Any]          # key -> value (numbers, lists; None = not observable)
    stds: dict[str, Any]            # key -> std (same shape)
    lines: list[str]
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    def report(self, cfg) -> str:
        return "\n".join([f"robotnav calibrate {self.tool}:"] + ["  " + ln for ln in self.lines])

    def section(self, measured: dict) -> dict:
        out: dict[str, Any] = {}
        for k, v in self.values.items():
            out[k] = v
            out[f"{k}_std"] = self.stds.get(k)
        out.update({k: v for k, v in self.extra.items() if k == "unobservable"})
        out["measured"] = measured
        return out

    def json(self, measured: dict) -> dict:
        out = self.section(measured)
        out.update({k: v for k, v in self.extra.items() if k != "unobservable"})
        return out


# -- IMU ---------------------------------------------------------------------------------------
def calibrate_imu(s: Session, args, initial: Pose2D) -> Result:
    s.check_clearance(0.0)  # it only rotates in place
    samples: list = []
    still_sets: list[tuple[list, float]] = []  # (samples, heading by the gyro)
    first = s.still(args.still_s).imu
    if len(first) < 100:
        raise CalibrationFailed(f"the IMU gave {len(first)} samples in {args.still_s:g} s standing still")
    samples += first
    still_sets.append((first, 0.0))
    gb0 = imu_fit.gyro_bias(np.array([x.gyro for x in first]))

    def heading_after(seq: list) -> float:  # the gyro's yaw (bias removed) at the end of the samples so far
        t = np.array([x.stamp for x in seq])
        gz = np.array([x.gyro[2] for x in seq]) - gb0.value[2]
        return float(np.sum(0.5 * (gz[1:] + gz[:-1]) * np.diff(t)))

    for k in range(4):  # four quarter turns, standing still at 90, 180 and 270 degrees
        _, moving = s.move(2, math.pi / 2, record=True)
        samples += moving.imu
        if k < 3:
            st = s.still(args.pose_s).imu
            samples += st
            still_sets.append((st, heading_after(samples)))
    gyro_still = np.concatenate([np.array([x.gyro for x in st]) for st, _ in still_sets])
    gb = imu_fit.gyro_bias(gyro_still)
    means, stds, heads = [], [], []
    for st, h in still_sets:
        a = np.array([x.accel for x in st])
        est = imu_fit.gyro_bias(a, block=max(10, len(a) // 10))  # the same mean-of-blocks statistic
        means.append(est.value)
        stds.append(est.std)
        heads.append(h)
    ab, tilt = imu_fit.accel_offsets(np.array(means), np.array(heads), np.array(stds))
    with_mag = [x for x in samples if x.mag is not None]
    if len(with_mag) < len(samples) // 2:
        raise CalibrationFailed(f"the IMU gave magnetometer readings in {len(with_mag)} of {len(samples)} samples")
    t = np.array([x.stamp for x in samples])
    gz = np.array([x.gyro[2] for x in samples]) - gb.value[2]
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (gz[1:] + gz[:-1]) * np.diff(t))])
    has = np.array([x.mag is not None for x in samples])
    mag = imu_fit.magnetometer(np.array([x.mag for x in with_mag]), yaw[has])
    W = mag.soft_iron_xy
    soft = [[W[0, 0], W[0, 1], 0.0], [W[1, 0], W[1, 1], 0.0], [0.0, 0.0, 1.0]]
    ws = mag.soft_iron_xy_std
    soft_std = [[ws[0, 0], ws[0, 1], None], [ws[1, 0], ws[1, 1], None], [None, None, None]]
    hard = [mag.hard_iron_xy[0] * 1e6, mag.hard_iron_xy[1] * 1e6, None]
    hard_std = [mag.hard_iron_xy_std[0] * 1e6, mag.hard_iron_xy_std[1] * 1e6, None]
    values = {"gyro_bias_radps": gb.value.tolist(), "accel_bias_mps2": ab.value.tolist(),
              "mag_hard_iron_uT": hard, "mag_soft_iron": soft}
    stds_ = {"gyro_bias_radps": gb.std.tolist(), "accel_bias_mps2": ab.std.tolist(),
             "mag_hard_iron_uT": hard_std, "mag_soft_iron": soft_std}
    unobservable = [
        "accel_scale: needs the sensor on its sides; accel_bias_mps2[2] is given for a scale of 1",
        f"mag_hard_iron_uT[2]: rotating level only shows it summed with the vertical field ({mag.z_mean_T * 1e6:.2f} uT)",
        "mag_soft_iron row 3 and column 3: need tilting; the 2 x 2 block is the correction up to a rotation "
        "(north is unknown), scaled to determinant 1",
    ]
    lines = [
        "gyro_bias_radps   = [" + ", ".join(_pm(v, e, ".5f") for v, e in zip(gb.value, gb.std, strict=True)) + "]",
        "accel_bias_mps2   = [" + ", ".join(_pm(v, e, ".4f") for v, e in zip(ab.value, ab.std, strict=True)) + "]"
        + f"  (floor tilt {math.hypot(*tilt):.3f} m/s^2 separated from it)",
        "mag_hard_iron_uT  = [" + ", ".join(_pm(v, e, ".3f") for v, e in zip(hard, hard_std, strict=True)) + "]",
        f"mag_soft_iron     = [[{W[0, 0]:.4f}, {W[0, 1]:.4f}], [{W[1, 0]:.4f}, {W[1, 1]:.4f}]] (x-y block; "
        f"horizontal field {mag.radius_T * 1e6:.2f} uT, fit residual {mag.residual_rms:.1%}, turned "
        f"{math.degrees(mag.turn_rad):.0f} degrees)",
        "not observable on a level robot: " + "; ".join(u.split(":")[0] for u in unobservable),
    ]
    return Result("imu", values, stds_, lines, {
        "unobservable": unobservable, "floor_tilt_mps2": tilt.tolist(),
        "mag_horizontal_field_uT": mag.radius_T * 1e6, "mag_fit_residual": mag.residual_rms,
        "samples": len(samples)})


# -- odometry ----------------------------------------------------------------------------------
def _leg(s: Session, cur: Matched, axis: int, amount: float) -> tuple[np.ndarray, Matched]:
    enc, _ = s.move(axis, amount)
    prior = cur.pose.compose(Pose2D(float(enc[0]), float(enc[1]), float(enc[2])))
    return enc, s.match_still(prior)


def calibrate_odometry(s: Session, args, initial: Pose2D) -> Result:
    g = s.cfg.geometry
    lever0 = g.lx_m + g.ly_m
    d = float(args.radius_m)
    s.check_clearance(d)
    if s.matcher is None:
        enc, _ = s.move(0, d)
        dist = math.hypot(enc[0], enc[1])
        measured = args.measured_distance_m
        if measured is None:
            measured = _ask_distance(dist)
        r, r_std = odometry.radius_from_measured(dist, measured, g.wheel_radius_m)
        lines = [f"wheel_radius_m = {_pm(r, r_std, '.6f')}  (config {g.wheel_radius_m:g}, {100 * (r / g.wheel_radius_m - 1):+.2f} %; "
                 f"{dist:.4f} m by the encoders, {measured:g} m measured)",
                 "lever_m: not measured without a map (spins need scan matching)"]
        return Result("odometry", {"wheel_radius_m": r, "lever_m": None}, {"wheel_radius_m": r_std, "lever_m": None},
                      lines, {"runs": {"straight_encoder_m": dist, "measured_m": measured}})
    cur = s.match_still(initial, searching=True)
    runs: list[odometry.Run] = []

    def record(kind: str, axis: int, amount: float) -> None:
        nonlocal cur
        enc, m = _leg(s, cur, axis, amount)
        runs.append(odometry.Run(kind, (float(enc[0]), float(enc[1]), float(enc[2])), tuple(cur.pose.as_array()),
                                 tuple(m.pose.as_array()), max(cur.pos_std_m, m.pos_std_m),
                                 max(cur.yaw_std_rad, m.yaw_std_rad)))
        cur = m

    for _ in range(args.repeats):
        record("straight", 0, d)
        record("straight", 0, -d)
    if s.kin.holonomic:  # one pair: the slip while strafing is a by-product, not a config value
        record("strafe", 1, d)
        record("strafe", 1, -d)
    def spin(sign: float) -> None:
        # a whole turn in quarters, matched at each stop: an error of several percent in the
        # lever or the radius is then a few degrees per match, well within the matcher's reach
        nonlocal cur
        start, enc_turn, true_turn = cur, 0.0, 0.0
        for _ in range(4):
            enc, m = _leg(s, cur, 2, sign * math.pi / 2)
            enc_turn += float(enc[2])
            true_turn += float(enc[2]) + math.remainder(m.pose.yaw - cur.pose.yaw - float(enc[2]), 2 * math.pi)
            cur = m
        p0 = start.pose
        runs.append(odometry.Run("spin", (0.0, 0.0, enc_turn), (p0.x, p0.y, p0.yaw),
                                 (cur.pose.x, cur.pose.y, p0.yaw + true_turn), max(start.pos_std_m, cur.pos_std_m),
                                 2.0 * max(start.yaw_std_rad, cur.yaw_std_rad)))  # four matches' errors add up

    for _ in range(args.turns):
        spin(1.0)
        spin(-1.0)
    est = odometry.estimate(runs, g.wheel_radius_m, lever0)
    lines = [f"wheel_radius_m = {_pm(est.wheel_radius_m, est.wheel_radius_m_std, '.6f')}  "
             f"(config {g.wheel_radius_m:g}: {100 * (est.wheel_radius_m / g.wheel_radius_m - 1):+.2f} %)"]
    if est.lever_m is not None:
        lines.append(f"lever_m        = {_pm(est.lever_m, est.lever_m_std, '.5f')}  (config lx + ly = {lever0:g}: "
                     f"{100 * (est.lever_m / lever0 - 1):+.2f} %)")
    if est.strafe_slip is not None:
        lines.append(f"strafe_slip    = {_pm(est.strafe_slip, est.strafe_slip_std, '.4f')}  "
                     "(1 - true / encoder sideways travel)")
    lines.append(f"from {len(runs)} runs of {d:g} m and {args.turns} turn(s) each way, scan-matched at rest")
    values = {"wheel_radius_m": est.wheel_radius_m, "lever_m": est.lever_m, "strafe_slip": est.strafe_slip}
    stds_ = {"wheel_radius_m": est.wheel_radius_m_std, "lever_m": est.lever_m_std, "strafe_slip": est.strafe_slip_std}
    return Result("odometry", values, stds_, lines, {"ratios": est.ratios})


def _ask_distance(enc_m: float) -> float:
    if not sys.stdin.isatty():
        raise UsageError("--measured-distance-m: required without --map when not run on a terminal")
    text = input(f"the robot drove {enc_m:.3f} m by its encoders: how far did it really move (m)? ")
    try:
        v = float(text)
    except ValueError:
        raise UsageError(f"measured distance: expected a number of metres, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise UsageError(f"measured distance: expected a distance > 0, got {text!r}")
    return v


# -- lidar mount -------------------------------------------------------------------------------
def calibrate_lidar(s: Session, args, initial: Pose2D) -> Result:
    lp = s.cfg.drivers.lidar.params
    believed = Pose2D(lp.mount_x_m, lp.mount_y_m, lp.mount_yaw_rad)
    d = float(args.radius_m)
    s.check_clearance(d)
    cur = s.match_still(initial, searching=True)
    matched = [cur]
    legs = []
    for _ in range(args.repeats):
        for sign in (1, -1):
            _, m = _leg(s, cur, 0, sign * d)
            legs.append((cur.pose.as_array(), m.pose.as_array(), sign))
            matched.append(m)
            cur = m
    stops = [cur.pose.as_array()]
    for _ in range(args.stops - 1):
        _, cur = _leg(s, cur, 2, 2 * math.pi / args.stops)
        stops.append(cur.pose.as_array())
        matched.append(cur)
    pos_std = float(np.median([m.pos_std_m for m in matched]))
    yaw_std = float(np.median([m.yaw_std_rad for m in matched]))
    est = lidar_mount.estimate(legs, np.array(stops), believed, pos_std, yaw_std)
    mt = est.mount
    yaw = float(math.remainder(mt.yaw, 2 * math.pi))
    lines = [f"mount_x_m     = {_pm(mt.x, est.x_std_m, '.4f')}  (config {believed.x:g})",
             f"mount_y_m     = {_pm(mt.y, est.y_std_m, '.4f')}  (config {believed.y:g})",
             f"mount_yaw_rad = {_pm(yaw, est.yaw_std_rad, '.5f')}  ({math.degrees(yaw):.2f} degrees; config "
             f"{believed.yaw:g})",
             f"from {len(legs)} straight legs of {d:g} m and {args.stops} stops of a rotation in place"]
    values = {"mount_x_m": mt.x, "mount_y_m": mt.y, "mount_yaw_rad": yaw}
    stds_ = {"mount_x_m": est.x_std_m, "mount_y_m": est.y_std_m, "mount_yaw_rad": est.yaw_std_rad}
    return Result("lidar", values, stds_, lines, {"rotation_centre_xy": list(est.centre_xy)})


TOOLS: dict[str, Callable[[Session, Any, Pose2D], Result]] = {
    "imu": calibrate_imu, "odometry": calibrate_odometry, "lidar": calibrate_lidar}
