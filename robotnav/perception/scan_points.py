"""Scan → points in base_link and in the map, de-skewed by the robot's motion during the revolution.

A lidar revolution takes ~0.1 s; a robot turning at 1 rad/s turns ~6 degrees meanwhile, which bends
a straight wall. Each beam ``i`` was measured at ``scan.stamp + time_offsets[i]``; holding the body
twist constant over the revolution, the base pose at that time is the reference pose composed with
the arc travelled in ``time_offsets[i] - t_ref`` (negative before the reference). Beams are mapped
through ``mount`` into that beam's base pose and then expressed in the reference base frame, all
beams at once.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np

from robotnav.core.types import ZERO_TWIST, BeamTrig, LaserScan, Pose2D, Twist2D
from robotnav.perception import _scan_kernels


def arc_deltas(twist: Twist2D, dt: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body-frame displacement (dx, dy, dyaw) after holding ``twist`` for each ``dt`` (vectorised).

    The exact arc of a constant body twist (same model as ``control.kinematics.integrate_twist``).
    """
    return _arc(twist, dt)[:3]


def _arc(twist: Twist2D, dt: np.ndarray):
    """``arc_deltas`` and the cos and sin of dyaw (computed for it anyway)."""
    dt = np.asarray(dt, dtype=float)
    vx, vy, wz = twist.vx, twist.vy, twist.wz
    dth = wz * dt
    s, c = np.sin(dth), np.cos(dth)
    if abs(wz) < 1e-9:
        return vx * dt, vy * dt, dth, c, s
    c1 = 1.0 - c
    return (vx * s - vy * c1) / wz, (vx * c1 + vy * s) / wz, dth, c, s


@dataclasses.dataclass(frozen=True, eq=False)
class ScanPoints:
    """The valid beams of one scan, de-skewed.

    ``points_base``: endpoints in base_link at the reference time ``t_ref``; ``points_map``: the
    same in the map frame; ``ranges``: their measured ranges; ``beam_index``: which beam of the scan
    each came from; ``dt``: when each was measured, relative to ``t_ref`` (s, <= 0 for ``end``);
    ``sensor_map``: the laser's position in the map at ``t_ref``.
    """

    t_ref: float
    points_base: np.ndarray
    points_map: np.ndarray
    ranges: np.ndarray
    beam_index: np.ndarray
    dt: np.ndarray
    sensor_map: np.ndarray
    invalid_count: int
    angle_increment: float


def reference_time(scan: LaserScan, pose_at: Literal["end", "start"] = "end") -> float:
    """The time the pose passed with a scan refers to: its last beam (``end``) or first (``start``)."""
    if pose_at == "start" or len(scan) == 0:
        return scan.stamp
    return scan.stamp + float(np.max(scan.time_offsets))


def scan_to_points(scan: LaserScan, pose: Pose2D, twist: Twist2D = ZERO_TWIST,
                   pose_at: Literal["end", "start"] = "end", beam_trig: BeamTrig | None = None) -> ScanPoints:
    """De-skewed valid endpoints of ``scan``; ``pose`` is the base pose at ``reference_time``.

    Invalid beams (NaN, inf, 0, outside [range_min, range_max]) are dropped and counted.
    ``beam_trig`` (optional) keeps the beams' cos/sin from one scan to the next.
    """
    mask = scan.valid_mask()
    idx = np.flatnonzero(mask)
    r = scan.ranges[idx]
    t_ref = reference_time(scan, pose_at)
    # beam endpoint in the laser frame, then base_link at the beam's own time
    m = scan.mount
    cm, sm = math.cos(m.yaw), math.sin(m.yaw)
    lx, ly = scan.laser_xy(idx, beam_trig)
    bx = m.x + cm * lx - sm * ly
    by = m.y + sm * lx + cm * ly
    # base pose at the beam time, relative to the reference base pose
    dt = (scan.stamp + scan.time_offsets[idx]) - t_ref
    dx, dy, dth, c, s = _arc(twist, dt)
    pb = np.empty((idx.size, 2))
    pb[:, 0] = dx + c * bx - s * by
    pb[:, 1] = dy + s * bx + c * by
    n = len(scan)
    inc = float((scan.angles.max() - scan.angles.min()) / (n - 1)) if n > 1 else 2 * math.pi
    return ScanPoints(
        t_ref=t_ref,
        points_base=pb,
        points_map=pose.transform_points(pb),
        ranges=r,
        beam_index=idx,
        dt=dt,
        sensor_map=np.array(pose.transform_points(np.array([[m.x, m.y]]))[0]),
        invalid_count=int(n - idx.size),
        angle_increment=abs(inc),
    )


@dataclasses.dataclass(frozen=True, eq=False)
class MapPoints:
    """A scan's :class:`ScanPoints` with their distances from the map's obstacles (``d_map``) and
    three masks of them: ``real`` (farther than the footprint from the base: not a self-hit),
    ``mark`` (real and far enough off the map to mark the local layer), ``near`` (real and within
    tracking range)."""

    points: ScanPoints
    d_map: np.ndarray
    real: np.ndarray
    mark: np.ndarray
    near: np.ndarray


def scan_to_map_points(scan: LaserScan, pose: Pose2D, twist: Twist2D, field, pose_at: Literal["end", "start"],
                       beam_trig: BeamTrig, self_m: float, ignore_m: float, ignore_per_m: float,
                       tracking_m: float) -> MapPoints:
    """:func:`scan_to_points`, the points' distances in ``field`` (a ``DistanceField``) and the
    masks of :class:`MapPoints`, in one compiled pass after the trig
    (:func:`robotnav.perception._scan_kernels.scan_points`; the same arithmetic, bit for bit)."""
    mask = scan.valid_mask()
    idx = np.flatnonzero(mask)
    r = scan.ranges[idx]
    t_ref = reference_time(scan, pose_at)
    ca, sa = beam_trig(scan.angles)
    dt = (scan.stamp + scan.time_offsets[idx]) - t_ref
    dth = twist.wz * dt
    s, c = np.sin(dth), np.cos(dth)
    m = scan.mount
    px, py, cp, sp = float(pose.x), float(pose.y), math.cos(pose.yaw), math.sin(pose.yaw)
    pb, pm, d_map, real, mark, near = _scan_kernels.scan_points(
        np.ascontiguousarray(r, dtype=float), ca, sa, idx, dt, c, s, float(m.x), float(m.y), math.cos(m.yaw),
        math.sin(m.yaw), float(twist.vx), float(twist.vy), float(twist.wz), px, py, cp, sp,
        *_scan_kernels._geometry(field), float(self_m), float(ignore_m), float(ignore_per_m), float(tracking_m))
    n = len(scan)
    inc = float((scan.angles.max() - scan.angles.min()) / (n - 1)) if n > 1 else 2 * math.pi
    sensor = np.array([px + cp * m.x - sp * m.y, py + sp * m.x + cp * m.y])  # (Pose2D.transform_points' arithmetic)
    points = ScanPoints(t_ref=t_ref, points_base=pb, points_map=pm, ranges=r, beam_index=idx, dt=dt,
                        sensor_map=sensor,
                        invalid_count=int(n - idx.size), angle_increment=abs(inc))
    return MapPoints(points, d_map, real, mark, near)
