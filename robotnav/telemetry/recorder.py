"""Telemetry: the control thread's side of the MCAP recording, the Foxglove live view and the black box.

Each cycle the control thread takes a :class:`~robotnav.telemetry.channels.Snapshot` of raw
values (the drivers' readings are immutable, so references; a few small array copies; nothing
encoded) and sends it as plain values (:mod:`robotnav.telemetry.wire`), pickled, to the writer process (:mod:`robotnav.telemetry.writer`) without
waiting: when the socket is full the snapshot is dropped and counted (``dropped``), so a slow SD
card or a slow viewer never holds up a cycle. The writer process encodes each snapshot once
(:func:`~robotnav.telemetry.channels.encode_cycle`) and hands the bytes to its sinks
(:mod:`robotnav.telemetry.sinks`):

- the recording (``--record FILE.mcap``, or ``--record-dir DIR --record-max-mb N``: files of at
  most N/4 MB, the oldest deleted while the directory's recordings exceed N MB);
- the live view (``--live [HOST:]PORT``): the Foxglove WebSocket server, each heavy channel
  decimated to its ``live_period_s``;
- the black box: the last ``blackbox_s`` seconds of every channel in a ring bounded in time and
  bytes, written to ``blackbox-*.mcap`` on a safety stop, a failed mission or a crash (also when
  this process dies without closing telemetry: the writer sees its socket close).

If the writer process dies, the failure is counted and logged, the loop goes on, and a new
writer is started (at most :data:`MAX_RESTARTS` times; ``--record FILE`` then continues in
``FILE-restartN.mcap``, a segment). :meth:`Telemetry.close` lets the writer finish and returns.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import pathlib
import pickle
import threading
from typing import Any, Callable

import numpy as np

from robotnav.core.types import Pose2D
from robotnav.telemetry.channels import Snapshot, grid_msg
from robotnav.telemetry.options import TelemetryOptions
from robotnav.telemetry.wire import pack
from robotnav.telemetry.writer import WriterGone, WriterProcess, writer_init

log = logging.getLogger(__name__)

MAX_RESTARTS = 3
"""How many times a writer process that died is replaced in one run."""

TRUTH_OBSTACLES_PERIOD_S = 0.1
"""The simulator's true obstacles are taken at 10 Hz (the live view's rate for them); the true pose
every cycle."""


@dataclasses.dataclass(frozen=True)
class LiveInfo:
    host: str
    port: int


class _LogHandler(logging.Handler):
    def __init__(self, tel: Telemetry) -> None:
        super().__init__(logging.INFO)
        self.tel = tel

    def emit(self, record: logging.LogRecord) -> None:
        if record.name.startswith("robotnav.telemetry"):
            return
        try:
            self.tel._send(("log", self.tel._now(), record.levelno, record.name, record.getMessage()), 0)
        except Exception:  # never let logging fail the caller
            pass


def _local_layer(perception: Any) -> tuple[np.ndarray, float, Pose2D]:
    """The local obstacle layer as (occupied cells, resolution, pose of cell [0, 0] in the map
    frame): what ``/costmap`` shows. Not ``perception.costmap()``, the static map's union with it:
    that may rebuild a clearance field (milliseconds) the stack did not ask for, and the static
    map is on ``/map`` already."""
    layer = getattr(perception, "layer", None)
    if layer is None:  # a perception without a local layer: its whole costmap
        cm = perception.costmap()
        return cm.occupied.copy(), float(cm.resolution), cm.origin
    cx, cy = (float(v) for v in layer.corner)
    return layer.occupied().copy(), float(layer.resolution), layer.frame.compose(Pose2D(cx, cy, 0.0))


class Telemetry:
    """Recording, live view and black box for one run. ``meta``: what replay needs to rebuild the
    stack (see :func:`robotnav.telemetry.session.run_meta`); ``truth``: in the simulator, a
    function ``truth(obstacles)`` returning the true pose and, when ``obstacles``, the (M, 5)
    obstacles x, y, vx, vy, radius (else None)."""

    def __init__(self, opts: TelemetryOptions, *, meta: dict, now: Callable[[], float], grid=None,
                 truth: Callable[[bool], tuple[Pose2D, Any]] | None = None) -> None:
        self.opts = opts
        self.meta = dict(meta)
        self._now = now
        self.truth = truth
        self.loop: Any = None
        self.dropped = 0
        self.cycles = 0
        self.blackbox_skipped = 0
        self.writer_failures = 0
        self.errors: list[str] = []
        self.live: LiveInfo | None = None
        self._last_dump_t = -math.inf
        self._last_path: Any = None
        self._meta_pending = False  # a mission change not yet sent to the writer
        self._next_costmap = -math.inf
        self._next_truth_obs = -math.inf
        self._stops_seen = 0
        self._failed_seen = False
        self._last_t = 0.0
        self._map_bytes = None if grid is None else grid_msg(0.0, grid.occupied, grid.resolution,
                                                             grid.origin).encode()
        self._writer: WriterProcess | None = None
        self._started = False
        self._lock = threading.Lock()  # a writer's replacement (the loop and the log handler send)
        self._child_stats: dict = {}
        self._handler: _LogHandler | None = None

    # set-up -------------------------------------------------------------------------------------
    def start(self) -> Telemetry:
        """Start the writer process and wait until its sinks are open (a second call does nothing).
        Raises RuntimeError when it cannot start (a sink failed to open)."""
        if self._started:
            return self
        o = self.opts
        self._writer = WriterProcess(writer_init(o, self.meta, self._map_bytes, segment=False)).start()
        self._started = True
        if o.live is not None:
            self.live = LiveInfo(o.live[0], int(self._writer.port or 0))
            log.info("live view: Foxglove WebSocket on ws://%s:%d", o.live[0], self.live.port)
        self._handler = _LogHandler(self)
        logging.getLogger().addHandler(self._handler)
        sinks = [f"recording {o.record or o.record_dir}" if (o.record or o.record_dir) else "",
                 f"live view on port {self.live.port}" if self.live else "",
                 f"black box ({o.blackbox_s:g} s) in {o.blackbox_dir}" if o.blackbox_dir else ""]
        self._send(("log", self._now(), logging.INFO, "robotnav.telemetry",
                    "telemetry: " + ", ".join(x for x in sinks if x)), 0)
        return self

    @property
    def writer_pid(self) -> int | None:
        w = self._writer
        return None if w is None else w.pid

    # the control thread's side ---------------------------------------------------------------
    def _send(self, item: tuple, timeout: float | None) -> bool:
        """Send ``item`` to the writer (``timeout``: 0 drops it when there is no room at once,
        None waits); False (and counted in ``dropped``) when it was not sent."""
        w = self._writer
        if w is None:
            self.dropped += 1
            return False
        try:
            data = pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)
            if w.send(data, timeout):
                return True
        except WriterGone as e:
            self._replace_writer(w, str(e))
        except Exception as e:  # a value that does not pickle, a message too large: not the robot's problem
            self._error(f"telemetry: could not send {item[0]}: {e!r}")
        self.dropped += 1
        return False

    def _error(self, msg: str) -> None:
        self.errors.append(msg)
        if len(self.errors) > 100:
            del self.errors[:50]
        log.error("%s", msg)

    def _replace_writer(self, dead: WriterProcess, why: str) -> None:
        with self._lock:
            if self._writer is not dead:  # another thread has replaced it already
                return
            self.writer_failures += 1
            code = None if dead.proc is None else dead.proc.poll()
            dead.kill()
            if self.writer_failures > MAX_RESTARTS:
                self._writer = None
                self._error(f"telemetry writer process ended ({why}, exit code {code}); "
                            f"{MAX_RESTARTS} restarts used: telemetry is off for the rest of the run")
                return
            opts = self.opts
            if opts.record is not None:
                p = pathlib.Path(opts.record)
                opts = dataclasses.replace(opts, record=p.with_name(f"{p.stem}-restart{self.writer_failures}{p.suffix}"))
            self._error(f"telemetry writer process ended ({why}, exit code {code}): started a new one"
                        + (f" recording to {opts.record}" if opts.record is not None else ""))
            w = WriterProcess(writer_init(opts, self.meta, self._map_bytes, segment=True))
            try:
                w.start(wait_ready=None)  # not waited for: its first messages queue in the socket
            except OSError as e:
                self._writer = None
                self._error(f"telemetry writer could not be restarted: {e!r}")
                return
            self._writer = w

    def on_cycle(self, now: float, stack: Any, inputs: Any, dwa: Any, est: Any = None) -> None:
        """Take one cycle's snapshot (references and a few small copies) and send it. ``est``: the
        estimate the stack used (default: asked for again)."""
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
            costmap = _local_layer(stack.perception)
        truth_pose = truth_obs = None
        if self.truth is not None:
            due = now >= self._next_truth_obs or now < self._next_truth_obs - 2 * TRUTH_OBSTACLES_PERIOD_S
            if due:
                self._next_truth_obs = now + TRUTH_OBSTACLES_PERIOD_S - 1e-9
            truth_pose, truth_obs = self.truth(due)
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
            else:
                continue
            self._meta_pending = True
        if self._meta_pending:  # never waited for on the control thread: retried next cycle if full
            self._meta_pending = not self._send(("meta", {"mission": self.meta["mission"]}),
                                                None if self.opts.lossless else 0)
        tracks = stack.current_tracks
        rows = np.array([[tr.position[0], tr.position[1], tr.velocity[0], tr.velocity[1], tr.radius]
                         for tr in tracks], dtype=float).reshape(-1, 5)
        snap = Snapshot(
            t=now, inputs=inputs, pose=rec.pose, cov=est.cov[:3, :3].copy(), healthy=est.healthy,
            health_reason=est.reason, requested=rec.command.twist, safe=stack.safety.last_command,
            status=str(getattr(rec.command.status, "value", rec.command.status)), reason=rec.command.reason,
            safety_cause=rec.safety_cause, stops=stops, local_goal=rec.local_goal,
            path=np.asarray(path.points) if new_path else None, tracks=rows,
            track_ids=[int(tr.id) for tr in tracks], dwa=dwa, costmap=costmap,
            truth_pose=truth_pose, truth_obstacles=truth_obs, cycle_ms=cycle_ms or 0.0,
            stage_ms=stage_ms or {}, overruns=0 if loop is None else loop.overruns, dropped=self.dropped)
        self._last_t = now
        self._send(("cycle", pack(snap), new_path), None if self.opts.lossless else 0)
        if n_stops > self._stops_seen:
            self.trigger(f"safety stop: {rec.safety_cause}", now)
        self._stops_seen = n_stops
        if stack.finished and stack.outcome.startswith("failed") and not self._failed_seen:
            self._failed_seen = True
            self.trigger(f"mission {stack.outcome}", now)

    def trigger(self, reason: str, now: float | None = None, force: bool = False) -> None:
        """Ask for the black box to be written (a safety stop, a fault, a crash)."""
        if self.opts.blackbox_dir is None:
            return
        t = self._last_t if now is None else now
        if not force and t - self._last_dump_t < self.opts.blackbox_min_interval_s:
            self.blackbox_skipped += 1
            return
        self._last_dump_t = t
        # a crash waits for room (it is the last); otherwise like a snapshot
        self._send(("dump", reason, t), 5.0 if force else (None if self.opts.lossless else 0))

    def close(self) -> None:
        """Let the writer write what it was sent and close the files and the server; wait for it."""
        if self._handler is not None:
            logging.getLogger().removeHandler(self._handler)
            self._handler = None
        with self._lock:
            w, self._writer = self._writer, None
        if w is not None:
            st = w.close()
            if st is None:
                self.writer_failures += 1
                self._error("telemetry writer process had ended before the run did: its last "
                            "messages are lost")
            else:
                self._child_stats = st

    def stats(self) -> dict:
        c = self._child_stats
        return {"cycles": self.cycles, "messages": int(c.get("messages", 0)),
                "dropped": self.dropped + int(c.get("dropped", 0)),
                "blackbox_files": list(c.get("blackbox_files", [])), "blackbox_skipped": self.blackbox_skipped,
                "record_files": list(c.get("record_files", [])),
                "errors": len(self.errors) + int(c.get("errors", 0)), "writer_failures": self.writer_failures,
                "writer_cpu_s": float(c.get("cpu_s", 0.0)), "writer_cycles": int(c.get("cycles", 0))}
