"""An MCAP recording as a :class:`robotnav.report.trace.RunTrace`, for ``robotnav report``.

Read with ``mcap`` (protobuf channels decoded by ``mcap-protobuf-support``, JSON ones with
``json``): the estimate from ``/pose``, the truth from ``/truth/pose`` (simulator only), each
plan from ``/plan``, people from ``/truth/obstacles`` (else the tracks of ``/tracks``, one per
track id), scans (exact beams from ``/robotnav/cycle``, mapped with the cycle's estimate) and DWA
candidates from ``/dwa``, both decimated to :data:`FRAME_PERIOD_S` for plots and animations.
"""

from __future__ import annotations

import collections
import json
import math
import pathlib
from typing import Any, Iterator

import numpy as np

from robotnav.core.errors import UsageError
from robotnav.core.types import Pose2D
from robotnav.report.trace import RunTrace

FRAME_PERIOD_S = 0.2
TOPICS = ["/robotnav/meta", "/pose", "/truth/pose", "/plan", "/tracks", "/truth/obstacles", "/dwa",
          "/cmd_vel", "/safety", "/robotnav/cycle"]


def _yaw(q: Any) -> float:
    return 2.0 * math.atan2(q.z, q.w)


def _messages(path: pathlib.Path, topics: list[str]) -> Iterator[tuple[str, float, Any]]:
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    with open(path, "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages(topics=topics, log_time_order=True):
            if channel.message_encoding == "json":
                obj = json.loads(msg.data)
            else:
                dec = decoders.get(channel.id)
                if dec is None:
                    found = factory.decoder_for(channel.message_encoding, schema)
                    if found is None:
                        continue  # an encoding this reader does not know: not ours
                    dec = decoders[channel.id] = found
                obj = dec(msg.data)
            yield channel.topic, msg.log_time / 1e9, obj


def trace_from_mcap(path: str | pathlib.Path) -> RunTrace:
    from robotnav.telemetry import raw
    from robotnav.telemetry.session import grid_from_json

    path = pathlib.Path(path)
    meta: dict | None = None
    est: list[tuple[float, float, float, float]] = []
    truth: list[tuple[float, float, float, float]] = []
    speed_t: list[tuple[float, float]] = []
    plans: list[tuple[float, np.ndarray]] = []
    people: dict[str, list[tuple[float, float, float]]] = collections.defaultdict(list)
    truth_people: dict[str, list[tuple[float, float, float]]] = collections.defaultdict(list)
    scans: list[tuple[float, np.ndarray]] = []
    dwa: list[tuple[float, list[np.ndarray]]] = []
    stops = 0
    next_scan = next_dwa = -math.inf
    try:
        for topic, t, m in _messages(path, TOPICS):
            if topic == "/robotnav/meta":
                meta = meta or m
            elif topic == "/pose":
                p = m.pose
                est.append((t, p.position.x, p.position.y, _yaw(p.orientation)))
            elif topic == "/truth/pose":
                p = m.pose
                truth.append((t, p.position.x, p.position.y, _yaw(p.orientation)))
            elif topic == "/plan":
                plans.append((t, np.array([[q.position.x, q.position.y] for q in m.poses], float).reshape(-1, 2)))
            elif topic in ("/tracks", "/truth/obstacles"):
                book = people if topic == "/tracks" else truth_people
                for e in m.entities:
                    for c in e.cylinders:
                        book[e.id].append((t, c.pose.position.x, c.pose.position.y))
            elif topic == "/dwa":
                if t >= next_dwa:
                    next_dwa = t + FRAME_PERIOD_S
                    lines = [np.array([[q.x, q.y] for q in ln.points], float).reshape(-1, 2)
                             for e in m.entities for ln in e.lines]
                    dwa.append((t, lines))
            elif topic == "/cmd_vel":
                speed_t.append((t, float(m.get("speed_mps", 0.0))))
            elif topic == "/safety":
                stops = int(sum((m.get("stops") or {}).values()))
            elif topic == "/robotnav/cycle":
                if "scan" in m and t >= next_scan and "out" in m:
                    next_scan = t + FRAME_PERIOD_S
                    sc = raw.scan_from_json(m["scan"])
                    pose = Pose2D(*m["out"]["pose"])
                    pts = pose.transform_points(sc.points_base())
                    scans.append((t, pts))
    except UsageError:
        raise
    except Exception as exc:
        raise UsageError(f"{path}: not a readable MCAP recording ({exc})") from None
    if meta is None and not est:
        raise UsageError(f"{path}: no /pose and no /robotnav/meta: not a robotnav recording")
    e = np.array(est, float).reshape(-1, 4)
    tr = np.array(truth, float).reshape(-1, 4)
    if speed_t:
        st = np.array(speed_t, float)
        speed = np.asarray(np.interp(e[:, 0], st[:, 0], st[:, 1])) if len(e) else np.zeros(0)
    else:
        speed = _speed_from_poses(e)
    ppl = truth_people if truth_people else people
    grid = start = goal = None
    title_bits = []
    if meta is not None:
        grid = grid_from_json(meta["map"]) if meta.get("map") else None
        ip = meta.get("initial_pose")
        start = (float(ip[0]), float(ip[1]), float(ip[2])) if ip else None
        goals = (meta.get("mission") or {}).get("goals") or []
        goal = (float(goals[-1][0]), float(goals[-1][1])) if goals else None
        title_bits.append(str(meta.get("scenario") or meta.get("command") or "run"))
        title_bits.append(str(meta.get("mode", "")))
    if len(e) >= 2:
        dist = float(np.sum(np.hypot(*np.diff(e[:, 1:3], axis=0).T)))
        title_bits.append(f"{e[-1, 0] - e[0, 0]:.1f} s, {dist:.2f} m driven")
        if goal is not None:
            title_bits.append(f"ends {math.hypot(e[-1, 1] - goal[0], e[-1, 2] - goal[1]):.2f} m from the goal")
    title_bits.append(f"{stops} safety stop{'s' if stops != 1 else ''}")
    return RunTrace(grid=grid, truth=tr, estimate=e, speed_mps=speed, plans=plans,
                    people=[np.array(v, float).reshape(-1, 3) for _, v in sorted(ppl.items())],
                    scans=scans, dwa=dwa, start=start, goal=goal,
                    title=" · ".join(b for b in title_bits if b))


def _speed_from_poses(e: np.ndarray) -> np.ndarray:
    if len(e) < 2:
        return np.zeros(len(e))
    d = np.hypot(np.gradient(e[:, 1]), np.gradient(e[:, 2]))
    dt = np.gradient(e[:, 0])
    return np.where(dt > 0, d / np.where(dt > 0, dt, 1.0), 0.0)
