"""Lossless JSON forms of what the stack consumed in one cycle, for replay.

The Foxglove channels are for eyes (``LaserScan`` assumes evenly spaced beams, ``/tf`` is in
float64 but an estimate's covariance is not); replay needs the exact bytes the stack was handed:
every array is kept as base64 of its little-endian float64 (int64 for encoder counts), every
scalar as a JSON number (Python's ``repr`` round-trips a float exactly).
"""

from __future__ import annotations

import base64
from typing import Any

import numpy as np

from robotnav.core.types import DeviceHealth, ImuSample, LaserScan, Pose2D, WheelState


def arr(a: np.ndarray, dtype: str = "<f8") -> str:
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")


def unarr(s: str, dtype: str = "<f8") -> np.ndarray:
    return np.frombuffer(base64.b64decode(s), dtype=dtype).astype(dtype[1:] if dtype[0] == "<" else dtype)


def pose_dict(p: Pose2D) -> list[float]:
    return [p.x, p.y, p.yaw]


def scan_to_json(s: LaserScan) -> dict[str, Any]:
    return {"stamp": s.stamp, "angles": arr(s.angles), "ranges": arr(s.ranges),
            "time_offsets": arr(s.time_offsets), "range_min": s.range_min, "range_max": s.range_max,
            "mount": pose_dict(s.mount), "frame": s.frame}


def scan_from_json(d: dict[str, Any]) -> LaserScan:
    return LaserScan(float(d["stamp"]), unarr(d["angles"]), unarr(d["ranges"]), unarr(d["time_offsets"]),
                     float(d["range_min"]), float(d["range_max"]), Pose2D(*d["mount"]), str(d["frame"]))


def imu_to_json(s: ImuSample) -> dict[str, Any]:
    return {"stamp": s.stamp, "accel": [float(v) for v in s.accel], "gyro": [float(v) for v in s.gyro],
            "mag": None if s.mag is None else [float(v) for v in s.mag]}


def imu_from_json(d: dict[str, Any]) -> ImuSample:
    return ImuSample(float(d["stamp"]), np.array(d["accel"], float), np.array(d["gyro"], float),
                     None if d.get("mag") is None else np.array(d["mag"], float))


def wheels_to_json(w: WheelState) -> dict[str, Any]:
    return {"stamp": w.stamp, "counts": [int(v) for v in w.encoder_counts],
            "speeds": [float(v) for v in w.wheel_speeds_radps]}


def wheels_from_json(d: dict[str, Any]) -> WheelState:
    return WheelState(float(d["stamp"]), np.array(d["counts"], np.int64), np.array(d["speeds"], float))


def health_to_json(h: DeviceHealth) -> list[Any]:
    return [bool(h.ok), bool(h.stale), None if h.age_s is None else float(h.age_s), str(h.status)]


def health_from_json(d: list[Any]) -> DeviceHealth:
    return DeviceHealth(bool(d[0]), bool(d[1]), None if d[2] is None else float(d[2]), str(d[3]))
