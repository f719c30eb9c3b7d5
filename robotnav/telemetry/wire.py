"""A cycle's snapshot as plain values for the writer process, and back.

Pickling the snapshot as it is costs the control thread more than the cycle's own bookkeeping:
each numpy array and each dataclass goes through Python-level ``__reduce_ex__`` code (tens of µs
apiece on the development machine, ~0.5 ms a cycle in all). :func:`pack` turns it into tuples of
floats, strings, dicts of those and ``bytes`` (an array's raw buffer, one ``memcpy``), which
pickle encodes in C; :func:`unpack`, in the writer process, rebuilds the same objects, bit for bit
(so ``robotnav replay`` of a recording is exact).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from robotnav.core.types import DeviceHealth, ImuSample, LaserScan, Pose2D, Twist2D, WheelState
from robotnav.telemetry.channels import Snapshot
from robotnav.telemetry.taps import DwaSnapshot, RawInputs

Packed = tuple


def _a(x: Any) -> tuple[str, tuple[int, ...], bytes]:
    a = np.asarray(x)
    return a.dtype.str, a.shape, a.tobytes()


def _ua(t: tuple[str, tuple[int, ...], bytes]) -> np.ndarray:
    dt, shape, b = t
    return np.frombuffer(b, dtype=dt).reshape(shape)


def _p(p: Pose2D) -> tuple[float, float, float]:
    return float(p.x), float(p.y), float(p.yaw)


def _tw(t: Any) -> tuple[float, float, float]:
    return float(t.vx), float(t.vy), float(t.wz)


# the drivers' readings hold 1-D float64 arrays (int64 encoder counts): their raw bytes suffice
def _f8(b: bytes) -> np.ndarray:
    return np.frombuffer(b, dtype=np.float64)


def _scan(s: LaserScan) -> tuple:
    return (float(s.stamp), s.angles.tobytes(), s.ranges.tobytes(), s.time_offsets.tobytes(), float(s.range_min),
            float(s.range_max), _p(s.mount), str(s.frame))


def _uscan(t: tuple) -> LaserScan:
    stamp, a, r, o, rmin, rmax, mount, frame = t
    return LaserScan(stamp, _f8(a), _f8(r), _f8(o), rmin, rmax, Pose2D(*mount), frame)


def _imu(s: ImuSample) -> tuple:
    return float(s.stamp), s.accel.tobytes(), s.gyro.tobytes(), None if s.mag is None else s.mag.tobytes()


def _uimu(t: tuple) -> ImuSample:
    return ImuSample(t[0], _f8(t[1]), _f8(t[2]), None if t[3] is None else _f8(t[3]))


def _health(h: DeviceHealth) -> tuple:
    return bool(h.ok), bool(h.stale), None if h.age_s is None else float(h.age_s), str(h.status), dict(h.counters)


def _inputs(inp: RawInputs) -> tuple:
    w = inp.wheels
    return (None if inp.scan is None else _scan(inp.scan),
            None if w is None else (float(w.stamp), w.encoder_counts.tobytes(), w.wheel_speeds_radps.tobytes()),
            [_imu(x) for x in inp.imu], {k: _health(h) for k, h in inp.health.items()},
            inp.wheel_cmd, inp.events)


def _uinputs(t: tuple) -> RawInputs:
    scan, w, imu, health, cmd, events = t
    return RawInputs(scan=None if scan is None else _uscan(scan),
                     wheels=None if w is None else WheelState(w[0], np.frombuffer(w[1], dtype=np.int64), _f8(w[2])),
                     imu=[_uimu(x) for x in imu], health={k: DeviceHealth(*h) for k, h in health.items()},
                     wheel_cmd=cmd, events=events)


def pack(s: Snapshot) -> Packed:
    """The snapshot as builtins (on the control thread: attribute reads and array copies only)."""
    d = s.dwa
    cm = s.costmap
    return (float(s.t), _inputs(s.inputs), _p(s.pose), None if s.cov is None else _a(s.cov), bool(s.healthy),
            str(s.health_reason), _tw(s.requested), _tw(s.safe), s.status, s.reason, s.safety_cause,
            dict(s.stops), None if s.local_goal is None else (float(s.local_goal[0]), float(s.local_goal[1])),
            None if s.path is None else _a(s.path), _a(s.tracks), list(s.track_ids),
            None if d is None else (_p(d.start), _a(d.candidates), _a(d.total), _a(d.admissible),
                                    int(d.best_index), _a(d.times)),
            None if cm is None else (_a(cm[0]), float(cm[1]), _p(cm[2])),
            None if s.truth_pose is None else _p(s.truth_pose),
            None if s.truth_obstacles is None else _a(s.truth_obstacles),
            float(s.cycle_ms), dict(s.stage_ms), int(s.overruns), int(s.dropped))


def unpack(t: Packed) -> Snapshot:
    """The snapshot :func:`pack` was given (in the writer process)."""
    (now, inputs, pose, cov, healthy, health_reason, req, safe, status, reason, cause, stops, local_goal,
     path, tracks, track_ids, dwa, costmap, truth_pose, truth_obs, cycle_ms, stage_ms, overruns, dropped) = t
    return Snapshot(
        t=now, inputs=_uinputs(inputs), pose=Pose2D(*pose), cov=None if cov is None else _ua(cov),
        healthy=healthy, health_reason=health_reason, requested=Twist2D(*req), safe=Twist2D(*safe),
        status=status, reason=reason, safety_cause=cause, stops=stops, local_goal=local_goal,
        path=None if path is None else _ua(path), tracks=_ua(tracks), track_ids=track_ids,
        dwa=None if dwa is None else DwaSnapshot(Pose2D(*dwa[0]), _ua(dwa[1]), _ua(dwa[2]), _ua(dwa[3]),
                                                 dwa[4], _ua(dwa[5])),
        costmap=None if costmap is None else (_ua(costmap[0]), costmap[1], Pose2D(*costmap[2])),
        truth_pose=None if truth_pose is None else Pose2D(*truth_pose),
        truth_obstacles=None if truth_obs is None else _ua(truth_obs),
        cycle_ms=cycle_ms, stage_ms=stage_ms, overruns=overruns, dropped=dropped)
