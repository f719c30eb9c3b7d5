"""Replay a recording: the recorded sensor data through localisation, perception and navigation.

``/robotnav/cycle`` holds, per control cycle, the time the loop ran it and exactly what the stack
read from its drivers then (new scan, new wheel state, IMU samples, driver health) and the events
before it (a new mission, a cancel, a pose reset). Replay builds the same stack
(:func:`robotnav.runtime.wiring.build_stack`) from the recorded configuration (or another one,
``--config``) and map, over *replay drivers* that hand out those recorded data, and runs its cycle
at the recorded times: deterministic, and as fast as the CPU allows. It compares each cycle's
estimate and command with the recorded ones.

Planning is replayed deterministically (a plan is applied ``navigation.plan_latency_s`` of
recorded time after it was asked for), also for a run on the robot whose planner took the time it
took: the estimate is replayed exactly whatever the planner does, the commands differ where the
recorded planning latency differed from that.

A file that starts mid-run (a rotated segment, a black box) starts from the first cycle's
recorded estimate: the filter's history before it is not in the file, so the figures differ more.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import tempfile
import time
from typing import Any, Iterator

from robotnav.core.errors import UsageError
from robotnav.core.types import DeviceHealth, ImuSample, LaserScan, Pose2D, WheelState, wrap_angle
from robotnav.telemetry import raw

_FRESH = DeviceHealth(True, False, 0.0, "ok (replay)")


def read_recording(path: pathlib.Path) -> tuple[dict, Iterator[dict]]:
    """(the run's meta, an iterator over the cycle records in time order)."""
    from mcap.reader import make_reader

    def messages(topics: list[str]) -> Iterator[Any]:
        with open(path, "rb") as f:
            yield from make_reader(f).iter_messages(topics=topics, log_time_order=True)

    try:
        meta = None
        for _schema, _ch, msg in messages(["/robotnav/meta"]):
            meta = json.loads(msg.data)
            break
    except Exception as e:  # not an MCAP file, truncated, ...
        raise UsageError(f"{path}: not a readable MCAP recording ({e})") from None
    if meta is None:
        raise UsageError(f"{path}: no /robotnav/meta channel (not recorded by robotnav --record?)")

    def cycles() -> Iterator[dict]:
        for _schema, _ch, msg in messages(["/robotnav/cycle"]):
            yield json.loads(msg.data)

    return meta, cycles()


class ReplayFeed:
    """The current cycle's recorded inputs, shared by the three replay drivers."""

    def __init__(self) -> None:
        self.scan: LaserScan | None = None
        self.wheels: WheelState | None = None
        self.imu: list[ImuSample] = []
        self.health: dict[str, DeviceHealth] = {}
        self.wheel_cmd: Any = None

    def load(self, c: dict) -> None:
        if "scan" in c:
            self.scan = raw.scan_from_json(c["scan"])
        if "wheels" in c:
            self.wheels = raw.wheels_from_json(c["wheels"])
        self.imu = [raw.imu_from_json(s) for s in c.get("imu", ())]
        self.health = {k: raw.health_from_json(v) for k, v in c.get("health", {}).items()}


class _ReplayDriver:
    def __init__(self, feed: ReplayFeed) -> None:
        self.feed = feed

    def open(self) -> None: ...

    def close(self) -> None: ...


class ReplayLidar(_ReplayDriver):
    def latest_scan(self) -> LaserScan | None:
        return self.feed.scan

    def health(self) -> DeviceHealth:
        return self.feed.health.get("lidar", _FRESH)


class ReplayImu(_ReplayDriver):
    def read_samples(self) -> list[ImuSample]:
        out, self.feed.imu = self.feed.imu, []
        return out

    def health(self) -> DeviceHealth:
        return self.feed.health.get("imu", _FRESH)


class ReplayMotors(_ReplayDriver):
    def latest_state(self) -> WheelState | None:
        return self.feed.wheels

    def link_health(self) -> DeviceHealth:
        return self.feed.health.get("motors", _FRESH)

    def command(self, wheel_speeds_radps) -> None:
        self.feed.wheel_cmd = wheel_speeds_radps

    def stop(self) -> None: ...


@dataclasses.dataclass
class _Diff:
    """Running differences, constant memory."""

    n: int = 0
    pos_max: float = 0.0
    pos_sum: float = 0.0
    yaw_max: float = 0.0
    cmd_max: float = 0.0
    status_mismatches: int = 0
    first_divergence_t: float | None = None

    def add(self, t: float, pos: float, yaw: float, cmd: float, status_same: bool, tol_m: float) -> None:
        self.n += 1
        self.pos_max, self.pos_sum = max(self.pos_max, pos), self.pos_sum + pos
        self.yaw_max, self.cmd_max = max(self.yaw_max, yaw), max(self.cmd_max, cmd)
        self.status_mismatches += 0 if status_same else 1
        if self.first_divergence_t is None and (pos > tol_m or cmd > 1e-6 or not status_same):
            self.first_divergence_t = t


def load_replay_config(meta: dict, config: str | None) -> Any:
    from robotnav.config import load_config
    from robotnav.core import resources

    if config is not None:
        return load_config(resources.resolve("config", config, "--config"))
    text = meta.get("config_yaml") or ""
    if not text:
        raise UsageError("the recording holds no configuration: give --config FILE")
    with tempfile.TemporaryDirectory(prefix="robotnav-replay-") as d:
        p = pathlib.Path(d) / (pathlib.Path(str(meta.get("config_source", "config.yaml"))).name or "config.yaml")
        p.write_text(text)
        cfg = load_config(p)
    object.__setattr__(cfg, "source", f"{meta.get('config_source', '?')} (as recorded)")
    return cfg


def _config_text(meta: dict, config: str | None) -> str:
    if config is None:
        return str(meta.get("config_yaml") or "")
    from robotnav.core import resources

    return pathlib.Path(resources.resolve("config", config, "--config")).read_text()


def replay(path: pathlib.Path, *, config: str | None = None, record: pathlib.Path | None = None,
           tolerance_m: float = 1e-3) -> dict:
    """Run the recording through the stack again; return the comparison (JSON-ready)."""
    from robotnav.runtime.loop import Stages
    from robotnav.runtime.stack import MissionPlan, goals_from
    from robotnav.runtime.wiring import Drivers, build_stack
    from robotnav.telemetry.session import grid_from_json

    meta, cycles = read_recording(path)
    cfg = load_replay_config(meta, config)
    grid = grid_from_json(meta["map"])
    it = iter(cycles)
    first = next(it, None)
    if first is None:
        raise UsageError(f"{path}: no recorded cycles")
    segment = bool(meta.get("segment"))
    if segment:  # no history before the file: start from the first cycle's estimate
        initial, t0 = Pose2D(*first["out"]["pose"]), float(first["t"])
    else:
        initial, t0 = Pose2D(*meta["initial_pose"]), float(meta["t0"])
    mission = meta.get("mission") or {"goals": [], "loop": False}
    feed = ReplayFeed()
    drivers = Drivers(ReplayLidar(feed), ReplayImu(feed), ReplayMotors(feed))  # type: ignore[arg-type]
    tel = None
    tap = None
    if record is not None:
        from robotnav.telemetry.options import TelemetryOptions
        from robotnav.telemetry.recorder import Telemetry
        from robotnav.telemetry.session import run_meta
        from robotnav.telemetry.taps import CycleTap, tap_drivers

        tap = CycleTap()
        drivers = tap_drivers(drivers, tap)
    stack = build_stack(cfg, grid, drivers, initial_pose=initial, t0=t0,
                        mission=MissionPlan(goals_from([g if g[2] is not None else g[:2] for g in mission["goals"]]),
                                            bool(mission["loop"])),
                        deterministic=True, mode=meta.get("mode"))
    body: Any = stack
    clock_t = [t0]
    if record is not None:
        from robotnav.telemetry.session import TappedStack

        assert tap is not None
        tel = Telemetry(TelemetryOptions(record=record, lossless=True),
                        meta=run_meta(cfg=cfg, grid=grid, initial_pose=initial, t0=t0,
                                      goals=stack.mission.goals, loop=stack.mission.loop,
                                      mode=str(meta.get("mode")), deterministic=True,
                                      command="replay", extra={"replayed_from": str(path)},
                                      config_yaml=_config_text(meta, config)),
                        now=lambda: clock_t[0], grid=grid).start()
        body = TappedStack(stack, tel, tap)
    stages = Stages(time.perf_counter, history=4096)
    diff = _Diff()
    wall0 = time.perf_counter()
    t_first = t_last = float(first["t"])
    try:
        for c in _chain(first, it, segment):
            t = float(c["t"])
            clock_t[0] = t_last = t
            feed.load(c)
            for ev in c.get("events", ()):
                _apply(body, ev)
            body.cycle(t, stages)
            rec = stack.last_record
            out = c.get("out")
            if rec is None or out is None:
                continue
            p, q = rec.pose, out["pose"]
            pos = math.hypot(p.x - q[0], p.y - q[1])
            yaw = abs(wrap_angle(p.yaw - q[2]))
            safe = stack.safety.last_command
            rc = out["cmd"]
            cmd = max(abs(safe.vx - rc["vx"]), abs(safe.vy - rc["vy"]), abs(safe.wz - rc["wz"]))
            status = str(getattr(rec.command.status, "value", rec.command.status))
            diff.add(t, pos, yaw, cmd, status == out.get("status"), tolerance_m)
    finally:
        stack.close()
        if tel is not None:
            tel.close()
    wall = time.perf_counter() - wall0
    return {"recording": str(path), "config": str(cfg.source), "segment": segment,
            "cycles": diff.n, "t_start_s": t_first, "t_end_s": t_last,
            "pose_diff_m_max": diff.pos_max, "pose_diff_m_mean": diff.pos_sum / max(diff.n, 1),
            "yaw_diff_rad_max": diff.yaw_max, "cmd_diff_max": diff.cmd_max,
            "status_mismatches": diff.status_mismatches, "first_divergence_t_s": diff.first_divergence_t,
            "within_tolerance": diff.pos_max <= tolerance_m, "tolerance_m": tolerance_m,
            "outcome": stack.outcome, "finished": bool(stack.finished),
            "safety_stops": stack.safety.stop_counts(), "wall_s": round(wall, 3),
            "record": None if record is None else str(record)}


def _chain(first: dict, it: Iterator[dict], segment: bool) -> Iterator[dict]:
    if not segment:
        yield first
    yield from it


def _apply(body: Any, ev: dict) -> None:
    from robotnav.runtime.stack import MissionPlan, goals_from

    kind = ev.get("kind")
    if kind == "mission":
        body.set_mission(MissionPlan(goals_from([g if g[2] is not None else g[:2] for g in ev["goals"]]),
                                     bool(ev["loop"])))
    elif kind == "cancel":
        body.cancel()
    elif kind == "pose":
        body.localizer.reset(Pose2D(*ev["pose"]), float(ev["t"]))
