"""The recorded channels: their schemas and how one cycle's snapshot becomes messages.

Foxglove schemas (protobuf, from ``foxglove-sdk``) where Foxglove has one, JSON Schema otherwise,
all in ROS frames: ``map`` (the static map's frame), ``odom`` (identity to ``map``: the EKF
estimates the pose in the map frame directly), ``base_link`` and ``laser``. ``/robotnav/cycle``
and ``/robotnav/meta`` carry the exact inputs and the run's set-up for ``robotnav replay``.
Encoding happens in the telemetry writer process, never on the control thread.
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any, Iterator

import numpy as np
from foxglove import messages as fm

from robotnav.core.types import Pose2D
from robotnav.telemetry import raw

MAP, ODOM, BASE, LASER = "map", "odom", "base_link", "laser"


@dataclasses.dataclass(frozen=True)
class ChannelSpec:
    topic: str
    schema_name: str
    schema_encoding: str     # "protobuf" | "jsonschema"
    schema_data: bytes
    message_encoding: str    # "protobuf" | "json"
    live_period_s: float = 0.0   # the live view's minimum interval between messages (decimation)
    live: bool = True


def _proto(topic: str, cls: Any, live_period_s: float = 0.0) -> ChannelSpec:
    s = cls.get_schema()
    return ChannelSpec(topic, s.name, s.encoding, bytes(s.data), "protobuf", live_period_s)


def _json(topic: str, name: str, props: dict[str, Any], live_period_s: float = 0.0,
          live: bool = True) -> ChannelSpec:
    schema = {"title": name, "type": "object", "properties": props}
    return ChannelSpec(topic, name, "jsonschema", json.dumps(schema).encode(), "json", live_period_s, live)


_NUM = {"type": "number"}
_VEC = {"type": "object", "properties": {"vx": _NUM, "vy": _NUM, "wz": _NUM}}

CHANNELS: tuple[ChannelSpec, ...] = (
    _proto("/map", fm.Grid, 5.0),
    _proto("/scan", fm.LaserScan, 0.2),
    _json("/imu", "robotnav.Imu", {"t": _NUM, "accel": {"type": "array"}, "gyro": {"type": "array"}}),
    _json("/wheels", "robotnav.Wheels", {"t": _NUM, "counts": {"type": "array"}, "speeds_radps": {"type": "array"},
                                         "command_radps": {"type": "array"}}),
    _proto("/tf", fm.FrameTransforms),
    _proto("/pose", fm.PoseInFrame),
    _json("/pose/covariance", "robotnav.PoseCovariance",
          {"t": _NUM, "cov_xy_yaw": {"type": "array"}, "position_std_m": _NUM, "yaw_std_rad": _NUM,
           "healthy": {"type": "boolean"}, "reason": {"type": "string"}}),
    _proto("/plan", fm.PosesInFrame),
    _proto("/local_goal", fm.PoseInFrame),
    _proto("/dwa", fm.SceneUpdate, 0.2),
    _proto("/tracks", fm.SceneUpdate, 0.1),
    _proto("/costmap", fm.Grid, 2.0),
    _json("/cmd_vel", "robotnav.CmdVel", {"t": _NUM, "requested": _VEC, "safe": _VEC, "speed_mps": _NUM,
                                          "status": {"type": "string"}, "reason": {"type": "string"}}),
    _json("/safety", "robotnav.Safety", {"t": _NUM, "stopped": {"type": "boolean"}, "cause": {"type": "string"},
                                         "stops": {"type": "object"}}),
    _json("/diagnostics", "robotnav.Diagnostics", {"t": _NUM, "cycle_ms": _NUM, "stage_ms": {"type": "object"},
                                                   "overruns": _NUM, "telemetry_dropped": _NUM,
                                                   "health": {"type": "object"}}),
    _proto("/log", fm.Log),
    _proto("/truth/pose", fm.PoseInFrame),
    _proto("/truth/obstacles", fm.SceneUpdate, 0.1),
    _json("/robotnav/meta", "robotnav.Meta", {"config_yaml": {"type": "string"}, "map": {"type": "object"}},
          live=False),
    _json("/robotnav/cycle", "robotnav.Cycle", {"t": _NUM, "scan": {"type": "object"}}, live=False),
)
SPECS = {c.topic: c for c in CHANNELS}


# ------------------------------------------------------------------------------------------------
# small builders
def ts(t: float) -> fm.Timestamp:
    return fm.Timestamp.from_epoch_secs(max(0.0, float(t)))


def quat(yaw: float) -> fm.Quaternion:
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def fpose(x: float, y: float, yaw: float, z: float = 0.0) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=float(x), y=float(y), z=z), orientation=quat(float(yaw)))


def color(r: float, g: float, b: float, a: float = 1.0) -> fm.Color:
    return fm.Color(r=r, g=g, b=b, a=a)


def grid_msg(t: float, occupied: np.ndarray, resolution: float, origin: Pose2D, value: int = 100) -> fm.Grid:
    """An occupancy raster as a Foxglove Grid (uint8 cell ``value`` where occupied, row 0 = y min)."""
    occ = np.asarray(occupied, bool)
    data = (occ.astype(np.uint8) * np.uint8(value)).tobytes()
    return fm.Grid(timestamp=ts(t), frame_id=MAP, pose=fpose(origin.x, origin.y, origin.yaw),
                   column_count=int(occ.shape[1]), cell_size=fm.Vector2(x=resolution, y=resolution),
                   row_stride=int(occ.shape[1]), cell_stride=1,
                   fields=[fm.PackedElementField(name="occupancy", offset=0,
                                                 type=fm.PackedElementFieldNumericType.Uint8)],
                   data=data)


def twist_dict(tw: Any) -> dict[str, float]:
    return {"vx": float(tw.vx), "vy": float(tw.vy), "wz": float(tw.wz)}


# ------------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Snapshot:
    """One cycle, as references and raw values taken on the control thread (nothing encoded yet;
    pickled to the writer process)."""

    t: float
    inputs: Any                      # taps.RawInputs
    pose: Pose2D
    cov: np.ndarray | None
    healthy: bool
    health_reason: str
    requested: Any                   # Twist2D
    safe: Any                        # Twist2D
    status: str
    reason: str
    safety_cause: str
    stops: dict[str, int]
    local_goal: tuple[float, float] | None
    path: np.ndarray | None          # the plan's (N, 2) points when it changed, else None
    tracks: np.ndarray               # (K, 5) x, y, vx, vy, radius of the tracked obstacles
    track_ids: list[int]
    dwa: Any                         # taps.DwaSnapshot | None
    costmap: tuple[np.ndarray, float, Pose2D] | None
    truth_pose: Pose2D | None
    truth_obstacles: np.ndarray | None   # (M, 5) x, y, vx, vy, radius
    cycle_ms: float
    stage_ms: dict[str, float]
    overruns: int
    dropped: int


def encode_cycle(s: Snapshot, *, new_path: bool, dwa_top: int = 5) -> Iterator[tuple[str, bytes]]:
    """The messages of one cycle, (topic, payload)."""
    t = s.t
    stamp = ts(t)
    inp = s.inputs
    # exact inputs for replay
    rawd: dict[str, Any] = {"t": t, "health": {k: raw.health_to_json(h) for k, h in inp.health.items()},
                            "imu": [raw.imu_to_json(x) for x in inp.imu]}
    if inp.scan is not None:
        rawd["scan"] = raw.scan_to_json(inp.scan)
    if inp.wheels is not None:
        rawd["wheels"] = raw.wheels_to_json(inp.wheels)
    if inp.events:
        rawd["events"] = inp.events
    rawd["out"] = {"pose": raw.pose_dict(s.pose), "cmd": twist_dict(s.safe), "req": twist_dict(s.requested),
                   "status": s.status}
    yield "/robotnav/cycle", json.dumps(rawd).encode()

    if inp.scan is not None:
        sc = inp.scan
        a = sc.angles
        ranges = np.where(sc.valid_mask(), sc.ranges, np.inf)
        yield "/scan", fm.LaserScan(timestamp=ts(sc.stamp), frame_id=LASER, pose=fpose(0, 0, 0),
                                    start_angle=float(a[0]) if len(a) else 0.0,
                                    end_angle=float(a[-1]) if len(a) else 0.0,
                                    ranges=ranges.tolist()).encode()
        m = sc.mount
        tf_laser = fm.FrameTransform(timestamp=stamp, parent_frame_id=BASE, child_frame_id=LASER,
                                     translation=fm.Vector3(x=m.x, y=m.y, z=0.1), rotation=quat(m.yaw))
    else:
        tf_laser = None
    for x in inp.imu:
        yield "/imu", json.dumps({"t": x.stamp, "accel": x.accel.tolist(), "gyro": x.gyro.tolist(),
                                  "mag": None if x.mag is None else x.mag.tolist()}).encode()
    if inp.wheels is not None or inp.wheel_cmd is not None:
        w = inp.wheels
        yield "/wheels", json.dumps({"t": t if w is None else w.stamp,
                                     "counts": None if w is None else w.encoder_counts.tolist(),
                                     "speeds_radps": None if w is None else w.wheel_speeds_radps.tolist(),
                                     "command_radps": None if inp.wheel_cmd is None else list(inp.wheel_cmd)}).encode()
    p = s.pose
    tfs = [fm.FrameTransform(timestamp=stamp, parent_frame_id=MAP, child_frame_id=ODOM,
                             translation=fm.Vector3(), rotation=quat(0.0)),
           fm.FrameTransform(timestamp=stamp, parent_frame_id=ODOM, child_frame_id=BASE,
                             translation=fm.Vector3(x=p.x, y=p.y, z=0.0), rotation=quat(p.yaw))]
    if tf_laser is not None:
        tfs.append(tf_laser)
    yield "/tf", fm.FrameTransforms(transforms=tfs).encode()
    yield "/pose", fm.PoseInFrame(timestamp=stamp, frame_id=MAP, pose=fpose(p.x, p.y, p.yaw)).encode()
    if s.cov is not None:
        c = np.asarray(s.cov)[:3, :3]
        yield "/pose/covariance", json.dumps({
            "t": t, "cov_xy_yaw": c.tolist(), "position_std_m": float(math.sqrt(max(0.0, c[0, 0] + c[1, 1]))),
            "yaw_std_rad": float(math.sqrt(max(0.0, c[2, 2]))), "healthy": s.healthy,
            "reason": s.health_reason}).encode()
    if new_path and s.path is not None:
        pts = np.asarray(s.path)
        yield "/plan", fm.PosesInFrame(timestamp=stamp, frame_id=MAP,
                                       poses=[fpose(x, y, 0.0) for x, y in pts]).encode()
    if s.local_goal is not None:
        gx, gy = s.local_goal
        yield "/local_goal", fm.PoseInFrame(timestamp=stamp, frame_id=MAP, pose=fpose(gx, gy, 0.0)).encode()
    if s.dwa is not None:
        yield "/dwa", _dwa_scene(s.dwa, stamp, dwa_top).encode()
    yield "/tracks", _obstacles_scene(s.tracks, stamp, "track", color(0.9, 0.1, 0.1, 0.6), s.track_ids).encode()
    if s.costmap is not None:
        occ, res, origin = s.costmap
        yield "/costmap", grid_msg(t, occ, res, origin).encode()
    yield "/cmd_vel", json.dumps({"t": t, "requested": twist_dict(s.requested), "safe": twist_dict(s.safe),
                                  "speed_mps": math.hypot(s.safe.vx, s.safe.vy), "status": s.status,
                                  "reason": s.reason}).encode()
    yield "/safety", json.dumps({"t": t, "stopped": bool(s.safety_cause), "cause": s.safety_cause,
                                 "stops": s.stops}).encode()
    yield "/diagnostics", json.dumps({
        "t": t, "cycle_ms": s.cycle_ms, "stage_ms": s.stage_ms, "overruns": s.overruns,
        "telemetry_dropped": s.dropped,
        "health": {k: {"ok": h.ok, "age_s": h.age_s, "status": h.status} for k, h in inp.health.items()}}).encode()
    if s.truth_pose is not None:
        q = s.truth_pose
        yield "/truth/pose", fm.PoseInFrame(timestamp=stamp, frame_id=MAP, pose=fpose(q.x, q.y, q.yaw)).encode()
    if s.truth_obstacles is not None:
        yield "/truth/obstacles", _obstacles_scene(s.truth_obstacles, stamp, "truth",
                                                   color(0.9, 0.5, 0.1, 0.6)).encode()


def _dwa_scene(d: Any, stamp: fm.Timestamp, top: int) -> fm.SceneUpdate:
    from robotnav.control.rollout import rollout_xy

    lines = []
    k = len(d.candidates)
    if k:
        score = np.where(d.admissible, d.total, -np.inf)
        order = [i for i in np.argsort(-score)[:top] if np.isfinite(score[i])]
        chosen = [d.best_index] if d.best_index >= 0 else []
        idx = chosen + [i for i in order if i != d.best_index]
        if idx:
            px, py = rollout_xy(d.start.x, d.start.y, d.start.yaw, d.candidates[idx], d.times)
            px, py = np.asarray(px), np.asarray(py)
            for j in range(len(idx)):
                xs, ys = d.start.x + px[:, j], d.start.y + py[:, j]
                best = j == 0 and d.best_index >= 0
                lines.append(fm.LinePrimitive(
                    type=fm.LinePrimitiveLineType.LineStrip, pose=fpose(0, 0, 0),
                    thickness=0.03 if best else 0.01, scale_invariant=False,
                    points=[fm.Point3(x=float(x), y=float(y), z=0.02) for x, y in zip(xs, ys, strict=True)],
                    color=color(0.1, 0.8, 0.2) if best else color(0.3, 0.5, 1.0, 0.5)))
    ent = fm.SceneEntity(timestamp=stamp, frame_id=MAP, id="dwa", lines=lines)
    return fm.SceneUpdate(entities=[ent])


_LIFETIME = fm.Duration.from_secs(0.5)  # an obstacle no longer reported fades from the 3-D view


def _obstacles_scene(rows: np.ndarray, stamp: fm.Timestamp, ns: str, col: fm.Color,
                     ids: list[int] | None = None) -> fm.SceneUpdate:
    """One entity per obstacle (``{ns}-{id}``): a cylinder and, when it moves, a velocity arrow."""
    ents = []
    rows = np.asarray(rows, float).reshape(-1, 5)
    for i, (x, y, vx, vy, r) in enumerate(rows):
        cyl = [fm.CylinderPrimitive(pose=fpose(x, y, 0.0, 0.15), size=fm.Vector3(x=2 * r, y=2 * r, z=0.3),
                                    bottom_scale=1.0, top_scale=1.0, color=col)]
        v = math.hypot(vx, vy)
        arrows = [fm.ArrowPrimitive(pose=fpose(x, y, math.atan2(vy, vx), 0.3), shaft_length=v,
                                    shaft_diameter=0.03, head_length=0.08, head_diameter=0.08,
                                    color=col)] if v > 1e-3 else []
        ents.append(fm.SceneEntity(timestamp=stamp, frame_id=MAP, id=f"{ns}-{i if ids is None else ids[i]}",
                                   lifetime=_LIFETIME, cylinders=cyl, arrows=arrows))
    return fm.SceneUpdate(entities=ents)


def log_msg(t: float, level: int, name: str, message: str) -> bytes:
    lv = (fm.LogLevel.Debug if level < 20 else fm.LogLevel.Info if level < 30 else
          fm.LogLevel.Warning if level < 40 else fm.LogLevel.Error)
    return fm.Log(timestamp=ts(t), level=lv, message=message, name=name).encode()
