"""Telemetry: one writer thread feeding an MCAP recording, the Foxglove live view and the black box.

The control thread only takes references (:class:`~robotnav.telemetry.channels.Snapshot`) and puts
them on a bounded queue without waiting; when the queue is full the snapshot is dropped and
counted (``dropped``), so a slow SD card or a slow viewer never holds up a cycle. The writer
thread encodes each snapshot once (:func:`~robotnav.telemetry.channels.encode_cycle`) and hands
the bytes to its sinks:

- the recording (``--record FILE.mcap``, or ``--record-dir DIR --record-max-mb N``: files of at
  most N/4 MB, the oldest deleted while the directory's recordings exceed N MB), written by the
  Foxglove SDK's MCAP writer;
- the live view (``--live [HOST:]PORT``): the Foxglove WebSocket server, each heavy channel
  decimated to its ``live_period_s`` (the server itself drops the oldest message of a client
  whose backlog is full);
- the black box: the last ``blackbox_s`` seconds of every channel in a ring bounded in time and
  bytes, written to ``blackbox-*.mcap`` on a safety stop, a failed mission or a crash.

The thread is joined by :meth:`Telemetry.close`.
"""

from __future__ import annotations

import collections
import json
import logging
import math
import os
import pathlib
import queue
import re
import threading
import time
from typing import Any, Callable

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from robotnav.core.types import Pose2D
from robotnav.telemetry.channels import (
    CHANNELS,
    SPECS,
    ChannelSpec,
    Snapshot,
    encode_cycle,
    grid_msg,
    log_msg,
)
from robotnav.telemetry.options import TelemetryOptions

log = logging.getLogger(__name__)

WRITE_WINDOW = 0.8
"""The writer works from a cycle's end to this fraction of the period after its start, so that it
does not hold the interpreter when the next cycle is due (Python threads share one GIL)."""

CHUNK_B = 256 * 1024
"""MCAP chunk size: a chunk is compressed (LZ4: fast, on the Pi too) in one call on the writer
thread, so small chunks keep each call short."""

SEGMENTS_PER_BUDGET = 4
"""``--record-max-mb N``: each file is at most N / 4 MB, so deleting the oldest keeps ≥ 3/4 of N."""


def _ns(t: float) -> int:
    return max(0, int(round(t * 1e9)))


def _schema(spec: ChannelSpec) -> foxglove.Schema:
    return foxglove.Schema(name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data)


class _ContextSink:
    """A foxglove Context with one channel per spec."""

    def __init__(self, specs: tuple[ChannelSpec, ...]) -> None:
        self.ctx = foxglove.Context()
        self.channels = {s.topic: foxglove.Channel(s.topic, schema=_schema(s), message_encoding=s.message_encoding,
                                                   context=self.ctx) for s in specs}

    def log(self, topic: str, payload: bytes, t: float) -> None:
        ch = self.channels.get(topic)
        if ch is not None:
            ch.log(payload, log_time=_ns(t))


class RecordSink(_ContextSink):
    """One MCAP file, or a rotating directory of them under a size budget."""

    def __init__(self, path: pathlib.Path | None, directory: pathlib.Path | None, max_mb: float,
                 on_open: Callable[[RecordSink], None]) -> None:
        super().__init__(CHANNELS)
        self.path, self.dir = path, directory
        self.budget_b = int(max_mb * 1e6)
        self.segment_b = max(64_000, self.budget_b // SEGMENTS_PER_BUDGET)
        self.on_open = on_open
        self.files: collections.deque[pathlib.Path] = collections.deque(maxlen=1000)  # opened, newest last
        self._writer: Any = None
        self._current: pathlib.Path | None = None
        self._in_file = 0
        self._seq = 0
        self._open()

    def _open(self) -> None:
        if self.dir is not None:
            self.dir.mkdir(parents=True, exist_ok=True)
            self._seq += 1
            stamp = time.strftime("%Y%m%d-%H%M%S")
            path = self.dir / f"robotnav-{stamp}-{os.getpid()}-{self._seq:04d}.mcap"
            chunk = max(16_384, min(CHUNK_B, self.segment_b // 8))
        else:
            assert self.path is not None
            path, chunk = self.path, CHUNK_B
            path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = foxglove.open_mcap(path, allow_overwrite=True, context=self.ctx,
                                          writer_options=MCAPWriteOptions(chunk_size=chunk,
                                                                                 compression=MCAPCompression.Lz4))
        self._current = path
        self._in_file = 0
        self.files.append(path)
        self.on_open(self)

    def log(self, topic: str, payload: bytes, t: float) -> None:
        super().log(topic, payload, t)
        self._in_file += len(payload)

    def after_cycle(self) -> None:
        """Rotate when the current file holds its share of the budget (counted before
        compression: the file on disk is no larger than that and its framing)."""
        if self.dir is None or self._in_file < self.segment_b:
            return
        self._writer.close()
        self._open()
        self._prune()

    def _prune(self) -> None:
        assert self.dir is not None
        files = sorted(self.dir.glob("robotnav-*.mcap"), key=lambda p: p.stat().st_mtime)
        total = sum(p.stat().st_size for p in files)
        for p in files:
            if total <= self.budget_b or p == self._current:
                break
            total -= p.stat().st_size
            try:
                p.unlink()
                log.info("recording: deleted %s (over --record-max-mb)", p)
            except OSError as e:
                log.warning("recording: could not delete %s: %s", p, e)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


class LiveSink(_ContextSink):
    def __init__(self, host: str, port: int) -> None:
        super().__init__(tuple(s for s in CHANNELS if s.live))
        self.server = foxglove.start_server(name="robotnav", host=host, port=port, context=self.ctx,
                                            message_backlog_size=256)
        self._last: dict[str, float] = {}

    @property
    def port(self) -> int:
        return int(self.server.port)

    def offer(self, topic: str, payload: bytes, t: float) -> None:
        spec = SPECS.get(topic)
        if spec is None or not spec.live:
            return
        last = self._last.get(topic, -math.inf)
        if spec.live_period_s and t - last < spec.live_period_s and t >= last:
            return
        self._last[topic] = t
        self.log(topic, payload, t)

    def close(self) -> None:
        self.server.stop()


class BlackBox:
    """The last ``seconds`` of messages (and at most ``max_bytes``), written out on demand."""

    def __init__(self, directory: pathlib.Path, seconds: float, max_bytes: int, keep: int) -> None:
        self.dir, self.seconds, self.max_bytes, self.keep = directory, float(seconds), int(max_bytes), int(keep)
        self._ring: collections.deque[tuple[float, str, bytes]] = collections.deque()
        self._bytes = 0
        self.files: collections.deque[pathlib.Path] = collections.deque(maxlen=1000)  # written, newest last

    def add(self, t: float, topic: str, payload: bytes) -> None:
        self._ring.append((t, topic, payload))
        self._bytes += len(payload)
        ring = self._ring
        while ring and (ring[0][0] < t - self.seconds or self._bytes > self.max_bytes):
            self._bytes -= len(ring.popleft()[2])

    def __len__(self) -> int:
        return len(self._ring)

    def dump(self, reason: str, t: float, meta: dict, map_bytes: bytes | None) -> pathlib.Path:
        from mcap.writer import CompressionType, Writer

        self.dir.mkdir(parents=True, exist_ok=True)
        slug = re.sub(r"[^a-z0-9]+", "-", reason.lower()).strip("-")[:40] or "event"
        path = self.dir / f"blackbox-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}-t{t:.1f}-{slug}.mcap"
        tmp = path.with_suffix(".part")
        with open(tmp, "wb") as f:
            w = Writer(f, compression=CompressionType.ZSTD)
            w.start(profile="", library="robotnav")
            ids: dict[str, int] = {}

            def channel(topic: str) -> int:
                if topic not in ids:
                    s = SPECS[topic]
                    sid = w.register_schema(s.schema_name, s.schema_encoding, s.schema_data)
                    ids[topic] = w.register_channel(topic, s.message_encoding, sid)
                return ids[topic]

            t0 = self._ring[0][0] if self._ring else t
            m = dict(meta, segment=True, blackbox_reason=reason)
            w.add_message(channel("/robotnav/meta"), _ns(t0), json.dumps(m).encode(), _ns(t0))
            if map_bytes is not None:
                w.add_message(channel("/map"), _ns(t0), map_bytes, _ns(t0))
            for tt, topic, payload in self._ring:
                w.add_message(channel(topic), _ns(tt), payload, _ns(tt))
            w.finish()
        tmp.replace(path)
        self.files.append(path)
        old = sorted(self.dir.glob("blackbox-*.mcap"), key=lambda p: p.stat().st_mtime)
        for p in old[:max(0, len(old) - self.keep)]:
            try:
                p.unlink()
            except OSError:
                pass
        return path


class _LogHandler(logging.Handler):
    def __init__(self, tel: Telemetry) -> None:
        super().__init__(logging.INFO)
        self.tel = tel

    def emit(self, record: logging.LogRecord) -> None:
        if record.name.startswith("robotnav.telemetry"):
            return
        try:
            self.tel._put(("log", self.tel._now(), record.levelno, record.name, record.getMessage()))
        except Exception:  # never let logging fail the caller
            pass


class Telemetry:
    """Recording, live view and black box for one run. ``meta``: what replay needs to rebuild the
    stack (see :func:`robotnav.telemetry.session.run_meta`); ``truth``: in the simulator, a
    function returning the true pose and the (M, 5) obstacles x, y, vx, vy, radius."""

    def __init__(self, opts: TelemetryOptions, *, meta: dict, now: Callable[[], float], grid=None,
                 truth: Callable[[], tuple[Pose2D, Any]] | None = None) -> None:
        self.opts = opts
        self.meta = dict(meta)
        self._now = now
        self.truth = truth
        self.loop: Any = None
        self._q: queue.Queue = queue.Queue(maxsize=opts.queue_size)
        self.dropped = 0
        self.cycles = 0
        self.written = 0
        self.blackbox_skipped = 0
        self._last_dump_t = -math.inf
        self._last_path: Any = None
        self._next_costmap = -math.inf
        self._stops_seen = 0
        self._failed_seen = False
        self._last_t = 0.0
        self._last_pose: Pose2D | None = None
        self._map_bytes = None if grid is None else grid_msg(0.0, grid.occupied, grid.resolution,
                                                             grid.origin).encode()
        self.record: RecordSink | None = None
        self.live: LiveSink | None = None
        self.blackbox: BlackBox | None = None
        self.errors: list[str] = []
        self._thread: threading.Thread | None = None
        self._handler: _LogHandler | None = None
        self._idle = threading.Event()  # set while no control cycle runs
        self._idle.set()
        self._gen = 0  # cycles ended
        self._closing = False
        self._began = -math.inf  # perf_counter at the start of the last cycle
        self.period_s = 1.0 / float(self.meta.get("rate_hz", 20.0))

    # set-up -------------------------------------------------------------------------------------
    def start(self) -> Telemetry:
        """Open the sinks and start the writer thread (a second call does nothing)."""
        if self._thread is not None:
            return self
        o = self.opts
        if o.record is not None or o.record_dir is not None:
            self.record = RecordSink(o.record, o.record_dir, o.record_max_mb, self._on_file_open)
        if o.live is not None:
            self.live = LiveSink(*o.live)
            log.info("live view: Foxglove WebSocket on ws://%s:%d", o.live[0], self.live.port)
        if o.blackbox_dir is not None:
            self.blackbox = BlackBox(o.blackbox_dir, o.blackbox_s, int(o.blackbox_max_mb * 1e6), o.blackbox_keep)
        self._thread = threading.Thread(target=self._run, name="telemetry-writer", daemon=True)
        self._thread.start()
        self._handler = _LogHandler(self)
        logging.getLogger().addHandler(self._handler)
        sinks = [f"recording {o.record or o.record_dir}" if self.record else "",
                 f"live view on port {self.live.port}" if self.live else "",
                 f"black box ({o.blackbox_s:g} s) in {o.blackbox_dir}" if self.blackbox else ""]
        self._put(("log", self._now(), logging.INFO, "robotnav.telemetry",
                   "telemetry: " + ", ".join(x for x in sinks if x)))
        return self

    def _on_file_open(self, sink: RecordSink) -> None:
        t = self._last_t
        sink.log("/robotnav/meta", json.dumps(self._segment_meta(segment=self.cycles > 0)).encode(), t)
        if self._map_bytes is not None:
            sink.log("/map", self._map_bytes, t)

    def _segment_meta(self, segment: bool) -> dict:
        m = dict(self.meta)
        if segment:
            m["segment"] = True
        return m

    # the control thread's side ---------------------------------------------------------------
    def _put(self, item: tuple) -> None:
        try:
            self._q.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def cycle_begin(self) -> None:
        if not self.opts.lossless:
            self._idle.clear()
            self._began = time.perf_counter()

    def cycle_end(self) -> None:
        self._gen += 1
        self._idle.set()

    def _wait_turn(self) -> None:
        """On the writer thread, between two messages: return when the control loop is idle and
        its next cycle is not due within the last :data:`WRITE_WINDOW` of its period."""
        if self.opts.lossless:
            return
        gen = None
        while True:
            self._idle.wait()
            now = time.perf_counter()
            if self._closing or now > self._began + 2 * self.period_s:
                return  # the loop has ended or pauses: nothing to sit out
            if gen is not None and self._gen == gen:
                time.sleep(0.002)  # sitting out the next cycle
                continue
            if now < self._began + self.period_s * WRITE_WINDOW:
                return
            gen = self._gen

    def on_cycle(self, now: float, stack: Any, inputs: Any, dwa: Any, est: Any = None) -> None:
        """Take one cycle's snapshot (references and a few small copies) and queue it. ``est``:
        the estimate the stack used (default: asked for again)."""
        self.cycles += 1
        rec = stack.last_record
        if rec is None:
            return
        if est is None:
            est = stack.localizer.estimate(now)
        path = stack.navigator.path
        new_path = path is not None and path is not self._last_path
        self._last_path = path
        costmap = None
        if now >= self._next_costmap:
            self._next_costmap = now + self.opts.costmap_period_s
            cm = stack.perception.costmap()
            costmap = (cm.occupied.copy(), float(cm.resolution), cm.origin)
        truth_pose = truth_obs = None
        if self.truth is not None:
            truth_pose, truth_obs = self.truth()
        cycle_ms = stage_ms = None
        loop = self.loop
        if loop is not None and loop.cycle_s.total:
            cycle_ms = loop.cycle_s.last() * 1e3
            stage_ms = {k: v.last() * 1e3 for k, v in loop.stages.samples.items()}
        stops = stack.safety.stop_counts()
        n_stops = sum(stops.values())
        for ev in inputs.events:  # the run's set-up as it is now, for a later segment's replay
            if ev["kind"] == "mission":
                self.meta["mission"] = {"goals": ev["goals"], "loop": ev["loop"]}
            elif ev["kind"] == "cancel":
                self.meta["mission"] = {"goals": [], "loop": False}
        snap = Snapshot(
            t=now, inputs=inputs, pose=rec.pose, cov=est.cov[:3, :3].copy(), healthy=est.healthy,
            health_reason=est.reason, requested=rec.command.twist, safe=stack.safety.last_command,
            status=str(getattr(rec.command.status, "value", rec.command.status)), reason=rec.command.reason,
            safety_cause=rec.safety_cause, stops=stops, local_goal=rec.local_goal,
            path=path if new_path else None, tracks=list(stack.current_tracks), dwa=dwa, costmap=costmap,
            truth_pose=truth_pose, truth_obstacles=truth_obs, cycle_ms=cycle_ms or 0.0,
            stage_ms=stage_ms or {}, overruns=0 if loop is None else loop.overruns, dropped=self.dropped)
        self._last_t, self._last_pose = now, rec.pose
        if self.opts.lossless:
            self._q.put(("cycle", snap, new_path))
        else:
            self._put(("cycle", snap, new_path))
        if n_stops > self._stops_seen:
            self.trigger(f"safety stop: {rec.safety_cause}", now)
        self._stops_seen = n_stops
        if stack.finished and stack.outcome.startswith("failed") and not self._failed_seen:
            self._failed_seen = True
            self.trigger(f"mission {stack.outcome}", now)

    def trigger(self, reason: str, now: float | None = None, force: bool = False) -> None:
        """Ask for the black box to be written (a safety stop, a fault, a crash)."""
        if self.blackbox is None:
            return
        t = self._last_t if now is None else now
        if not force and t - self._last_dump_t < self.opts.blackbox_min_interval_s:
            self.blackbox_skipped += 1
            return
        self._last_dump_t = t
        if force:
            self._q.put(("dump", reason, t), timeout=5.0)  # a crash: wait for room, it is the last
        else:
            self._put(("dump", reason, t))

    # the writer thread ---------------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            item = self._q.get()
            kind = item[0]
            try:
                if kind == "stop":
                    return
                if kind == "cycle":
                    _, snap, new_path = item
                    self._emit(snap.t, encode_cycle(snap, new_path=new_path))
                    if self.record is not None:
                        self.record.after_cycle()
                elif kind == "log":
                    _, t, level, name, msg = item
                    self._emit(t, [("/log", log_msg(t, level, name, msg))])
                elif kind == "dump":
                    _, reason, t = item
                    if self.blackbox is not None:
                        meta = dict(self.meta)
                        p = self.blackbox.dump(reason, t, meta, self._map_bytes)
                        log.warning("black box written: %s (%s)", p, reason)
            except Exception as e:  # a writer failure must not stop the robot: counted and logged
                self.errors.append(repr(e))
                if len(self.errors) > 100:
                    del self.errors[:50]
                log.exception("telemetry writer: %s failed", kind)

    def _emit(self, t: float, messages) -> None:
        live_map = self.live is not None
        wait = self._wait_turn
        wait()  # a control cycle runs or is due: let it have the interpreter (the GIL)
        for topic, payload in messages:  # encoded lazily, one message at a time
            self.written += 1
            if self.blackbox is not None:
                self.blackbox.add(t, topic, payload)
            if self.record is not None:
                self.record.log(topic, payload, t)
            if self.live is not None:
                self.live.offer(topic, payload, t)
            wait()
        if live_map and self._map_bytes is not None:
            assert self.live is not None
            self.live.offer("/map", self._map_bytes, t)

    def close(self) -> None:
        """Flush the queue, join the writer thread, close the files and the server."""
        if self._handler is not None:
            logging.getLogger().removeHandler(self._handler)
            self._handler = None
        self._closing = True
        if self._thread is not None:
            self._q.put(("stop",))
            self._thread.join(timeout=30.0)
            self._thread = None
        if self.record is not None:
            self.record.close()
        if self.live is not None:
            self.live.close()

    def stats(self) -> dict:
        return {"cycles": self.cycles, "messages": self.written, "dropped": self.dropped,
                "blackbox_files": [str(p) for p in (self.blackbox.files if self.blackbox else [])],
                "blackbox_skipped": self.blackbox_skipped,
                "record_files": [str(p) for p in (self.record.files if self.record else [])],
                "errors": len(self.errors)}
