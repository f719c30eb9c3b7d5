"""The telemetry writer's sinks: an MCAP recording (one file or a rotating directory), the Foxglove
live view and the black box. They run in the writer process (:mod:`robotnav.telemetry.writer`),
never on the control thread."""

from __future__ import annotations

import collections
import json
import logging
import math
import os
import pathlib
import re
import time
from typing import Any, Callable

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from robotnav.telemetry.channels import CHANNELS, SPECS, ChannelSpec

log = logging.getLogger(__name__)

CHUNK_B = 256 * 1024
"""MCAP chunk size: a chunk is compressed (LZ4: fast, on the Pi too) in one call in the writer
process, so small chunks keep each call short."""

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
