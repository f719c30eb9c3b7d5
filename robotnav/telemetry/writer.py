"""The telemetry writer: a child process that encodes each cycle and writes it to the sinks.

Encoding a cycle into Foxglove messages is Python (protobuf builders, JSON) and costs more than
the cycle's own bookkeeping; on a thread of the robot's process it held the interpreter lock (GIL)
while the control loop needed it, which showed as late cycles (a p99 effect: a thread that wants
the GIL waits up to the 5 ms switch interval). In a child process it has its own interpreter, and
it runs niced with the ``SCHED_BATCH`` policy (:func:`robotnav.core.sched.yield_to_loop`), so on a busy core the
kernel lets the loop go first.

The control thread pickles each cycle's snapshot as plain values (:mod:`robotnav.telemetry.wire`:
~30 kB, some tens of µs) and sends it as one message on a socketpair without waiting
(``SOCK_SEQPACKET``: a message goes whole or not at all; when the socket is full the snapshot is
dropped and counted). In the child a reader thread drains the socket every :data:`POLL_S` into a
bounded queue (it never blocks in ``recv``, so a send wakes no process: see :func:`_reader`), so a
slow disk or a black box being written does not back up the socket; the main thread decodes,
encodes and writes (:class:`Writer`: the recording, the live view, the black box ring).

The child is started with ``subprocess`` (a fresh interpreter that inherits no descriptor but its
end of the socket: no serial port, no I2C bus, unlike a fork) and ignores the stop signals (the
parent, which handles Ctrl-C and SIGTERM, closes it in order). It outlives a crashed parent on
purpose, briefly: when the socket reads end-of-file without a ``stop`` (the robot's process died,
however), it writes the black box, closes the recording and exits. Where ``SOCK_SEQPACKET`` does
not exist (not Linux), the messages are framed on a stream socket, the reader blocks on it and
the parent waits for room instead of dropping.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import pathlib
import pickle
import queue
import select
import socket
import subprocess
import sys
import threading
import time
from typing import Any

from robotnav.core.sched import ignore_stop_signals, yield_to_loop

log = logging.getLogger(__name__)

NICENESS = 10
"""The writer runs at this niceness: on a core the control loop also wants, the loop goes first."""

SNDBUF_B = 4 << 20
"""Asked for on the parent's end (the kernel caps it at ``net.core.wmem_max``)."""

POLL_S = 0.05
"""The child's reader drains the socket this often (see :func:`_reader`)."""

MAX_MESSAGE_B = 16 << 20
"""The child's receive buffer: larger than any send buffer, so a message is never truncated."""


PARENT_GONE = "crash: the robotnav process ended without closing telemetry"


class WriterGone(Exception):
    """The writer process is gone (it died, or was never started)."""


def _packet_kind() -> int | None:
    kind = getattr(socket, "SOCK_SEQPACKET", None)
    if kind is None or not hasattr(socket, "AF_UNIX"):
        return None
    try:
        a, b = socket.socketpair(socket.AF_UNIX, kind)
    except OSError:
        return None
    a.close()
    b.close()
    return kind


class Link:
    """One end of the socket, carrying whole messages (bytes)."""

    def __init__(self, sock: socket.socket, packet: bool) -> None:
        self.sock, self.packet = sock, packet
        self._send_lock = threading.Lock()  # the stream framing: one message at a time

    def send(self, data: bytes, timeout: float | None) -> bool:
        """Send one message; False when there is no room within ``timeout`` (0: do not wait; None:
        wait as long as it takes). Raises :class:`WriterGone` when the other end is closed."""
        try:
            if not self.packet:  # a stream: framed, and always waits (see the module's doc)
                with self._send_lock:
                    self.sock.sendall(len(data).to_bytes(8, "little") + data)
                return True
            deadline = None if timeout is None else time.monotonic() + timeout
            while True:
                try:
                    self.sock.send(data, socket.MSG_DONTWAIT)
                    return True
                except BlockingIOError:
                    if timeout == 0:
                        return False
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                # writable once a quarter of the buffer is in use at most: room for a snapshot
                _, w, _ = select.select([], [self.sock], [], left)
                if not w:
                    return False
        except ConnectionError as e:  # broken pipe, reset, refused
            raise WriterGone(repr(e)) from None
        except OSError as e:
            if e.errno in _GONE_ERRNOS:
                raise WriterGone(repr(e)) from None
            raise  # e.g. a message larger than the socket's buffer: the caller counts it

    def recv(self, buf: memoryview, timeout: float | None = None) -> int | None:
        """One message into ``buf``: its length (0: the other end closed), None on a timeout."""
        if timeout is not None:
            r, _, _ = select.select([self.sock], [], [], timeout)
            if not r:
                return None
        if self.packet:
            return self.sock.recv_into(buf)
        head = self._read_exact(8)
        if head is None:
            return 0
        n = int.from_bytes(head, "little")
        got = 0
        while got < n:
            k = self.sock.recv_into(buf[got:n])
            if k == 0:
                return 0
            got += k
        return n

    def _read_exact(self, n: int) -> bytes | None:
        out = b""
        while len(out) < n:
            chunk = self.sock.recv(n - len(out))
            if not chunk:
                return None
            out += chunk
        return out

    def close(self) -> None:
        self.sock.close()


def _gone_errnos() -> frozenset[int]:
    import errno

    return frozenset({errno.EPIPE, errno.ECONNRESET, errno.ECONNREFUSED, errno.ENOTCONN, errno.EBADF})


_GONE_ERRNOS = _gone_errnos()


# ------------------------------------------------------------------------------------------------
# the parent's side
class WriterProcess:
    """Starts the writer child and sends it pickled items (see the module's doc)."""

    def __init__(self, init: dict) -> None:
        self.init = init
        self.proc: subprocess.Popen | None = None
        self.link: Link | None = None
        self.port: int | None = None

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def start(self, wait_ready: float | None = 60.0) -> WriterProcess:
        """Start the child; with ``wait_ready``, wait (that many seconds at most) for its sinks to be
        open (the live view's port is known then). Raises RuntimeError if it fails to start."""
        kind = _packet_kind()
        if kind is not None:
            mine, theirs = socket.socketpair(socket.AF_UNIX, kind)
        else:
            mine, theirs = socket.socketpair()
        try:
            mine.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SNDBUF_B)
        except OSError:
            pass
        root = str(pathlib.Path(__file__).resolve().parents[2])
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
        cmd = [sys.executable, "-m", "robotnav.telemetry.writer", str(theirs.fileno()), "1" if kind else "0"]
        try:
            self.proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, pass_fds=(theirs.fileno(),), env=env,
                                         close_fds=True)
        except BaseException:  # no process (EAGAIN, ENOMEM): no socket left open either
            mine.close()
            theirs.close()
            raise
        try:
            self._hand_over(mine, theirs, kind is not None, wait_ready)
        except BaseException:  # a stop asked for during start-up (or a failed start): no child left
            if self.link is None:
                mine.close()
            self.kill()
            raise
        return self

    def _hand_over(self, mine: socket.socket, theirs: socket.socket, packet: bool,
                   wait_ready: float | None) -> None:
        """Give the child its set-up; with ``wait_ready``, wait for its answer."""
        theirs.close()  # its end lives in the child only: the child's death is EOF here
        self.link = Link(mine, packet)
        blob = pickle.dumps(self.init, protocol=pickle.HIGHEST_PROTOCOL)
        assert self.proc is not None and self.proc.stdin is not None
        stdin = self.proc.stdin

        def feed() -> None:  # the set-up (the map, the configuration) may exceed a pipe's buffer
            try:
                stdin.write(blob)
                stdin.close()
            except OSError:
                pass

        threading.Thread(target=feed, name="telemetry-writer-setup", daemon=True).start()
        if wait_ready is not None:
            reply = self.receive(wait_ready)
            if reply is None or reply[0] != "ready":
                code = self.proc.poll()
                why = reply[1] if reply is not None and reply[0] == "failed" else (
                    f"exit code {code}" if code is not None else f"no answer in {wait_ready:g} s")
                raise RuntimeError(f"telemetry writer did not start: {why}")
            self.port = reply[1]

    def send(self, data: bytes, timeout: float | None) -> bool:
        if self.link is None:
            raise WriterGone("not started")
        return self.link.send(data, timeout)

    def receive(self, timeout: float) -> tuple | None:
        """The child's next reply (``ready``, ``failed``, ``stats``), None on timeout or EOF."""
        if self.link is None:
            return None
        buf = memoryview(bytearray(1 << 20))
        try:
            n = self.link.recv(buf, timeout)
        except OSError:
            return None
        if not n:
            return None
        return pickle.loads(buf[:n])

    def close(self, timeout: float = 60.0) -> dict | None:
        """Ask the child to finish (the queue written, the files closed) and return its stats;
        None if it had died."""
        stats = None
        if self.link is not None:
            try:
                if not self.link.send(STOP, timeout):  # hung, or too far behind to take the stop
                    log.warning("telemetry writer took no stop in %.0f s: killed", timeout)
                    self.kill()
                    self.proc = None
                    return None
                while True:  # a restarted child's "ready" may come first
                    reply = self.receive(timeout)
                    if reply is None:
                        break
                    if reply[0] == "stats":
                        stats = reply[1]
                        break
            except WriterGone:
                pass
            self.link.close()
            self.link = None
        if self.proc is not None:
            try:
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                log.warning("telemetry writer did not finish in %.0f s: killed", timeout)
                self.kill()
            self.proc = None
        return stats

    def kill(self) -> None:
        """SIGKILL the child and reap it (never raises: it runs on the control thread when the
        writer is replaced; a child the kernel has not reaped within a second is left to it)."""
        if self.proc is not None:
            try:
                self.proc.kill()
                self.proc.wait(timeout=1.0)
            except (OSError, subprocess.TimeoutExpired) as e:
                log.warning("telemetry writer %s: not reaped after SIGKILL (%r)", self.proc.pid, e)
        if self.link is not None:
            self.link.close()
            self.link = None


# ------------------------------------------------------------------------------------------------
# the child's side
class Writer:
    """Turns the items the control thread sent into messages for the sinks (in the child)."""

    def __init__(self, opts: Any, meta: dict, map_bytes: bytes | None, *, segment: bool = False) -> None:
        from robotnav.telemetry.sinks import BlackBox, LiveSink, RecordSink

        self.opts, self.meta, self._map_bytes, self.segment = opts, dict(meta), map_bytes, segment
        self.cycles = self.written = 0
        self.errors: list[str] = []
        self._last_t = 0.0
        self.record = self.live = self.blackbox = None
        o = opts
        if o.record is not None or o.record_dir is not None:
            self.record = RecordSink(o.record, o.record_dir, o.record_max_mb, self._on_file_open)
        if o.live is not None:
            self.live = LiveSink(*o.live)
        if o.blackbox_dir is not None:
            self.blackbox = BlackBox(o.blackbox_dir, o.blackbox_s, int(o.blackbox_max_mb * 1e6), o.blackbox_keep)

    def _on_file_open(self, sink: Any) -> None:
        m = dict(self.meta)
        if self.segment or self.cycles > 0:
            m["segment"] = True
        sink.log("/robotnav/meta", json.dumps(m).encode(), self._last_t)
        if self._map_bytes is not None:
            sink.log("/map", self._map_bytes, self._last_t)

    def handle(self, item: tuple) -> None:
        from robotnav.telemetry.channels import encode_cycle, log_msg
        from robotnav.telemetry.wire import unpack

        kind = item[0]
        try:
            if kind == "cycle":
                snap, new_path = unpack(item[1]), item[2]
                self.cycles += 1
                self._last_t = snap.t
                self._emit(snap.t, encode_cycle(snap, new_path=new_path))
                if self.record is not None:
                    self.record.after_cycle()
            elif kind == "log":
                _, t, level, name, msg = item
                self._emit(t, [("/log", log_msg(t, level, name, msg))])
            elif kind == "meta":
                self.meta.update(item[1])
            elif kind == "dump":
                _, reason, t = item
                self.dump(reason, t)
        except Exception as e:  # a failure must not stop the writer: counted and logged
            self.errors.append(repr(e))
            if len(self.errors) > 100:
                del self.errors[:50]
            log.exception("telemetry writer: %s failed", kind)

    def dump(self, reason: str, t: float) -> None:
        if self.blackbox is not None:
            p = self.blackbox.dump(reason, t, dict(self.meta), self._map_bytes)
            log.warning("black box written: %s (%s)", p, reason)

    def _emit(self, t: float, messages: Any) -> None:
        for topic, payload in messages:
            self.written += 1
            if self.blackbox is not None:
                self.blackbox.add(t, topic, payload)
            if self.record is not None:
                self.record.log(topic, payload, t)
            if self.live is not None:
                self.live.offer(topic, payload, t)
        if self.live is not None and self._map_bytes is not None:
            self.live.offer("/map", self._map_bytes, t)

    def close(self) -> None:
        if self.record is not None:
            self.record.close()
        if self.live is not None:
            self.live.close()

    def stats(self, dropped: int, cpu_s: float) -> dict:
        return {"cycles": self.cycles, "messages": self.written, "dropped": dropped, "cpu_s": cpu_s,
                "blackbox_files": [str(p) for p in (self.blackbox.files if self.blackbox else [])],
                "record_files": [str(p) for p in (self.record.files if self.record else [])],
                "errors": len(self.errors)}


def _reader(link: Link, q: queue.Queue, lossless: bool, counts: dict, poll_s: float = POLL_S) -> None:
    """The child's reader thread: socket -> queue (None: the parent is gone). With whole messages
    (Linux) it does not wait on the socket but drains it every ``poll_s``: a snapshot sent then
    wakes no one, so the send is a copy into the socket's buffer (a reader blocked in ``recv`` is
    woken by each send, and on the busy development machine the send then took 5-8 ms at p90,
    against 0.04 ms at the median)."""
    buf = memoryview(bytearray(MAX_MESSAGE_B))
    while True:
        try:
            n = link.recv(buf, 0.0 if link.packet else None)
        except OSError:
            n = 0
        if n is None:  # nothing waiting
            time.sleep(poll_s)
            continue
        if not n:
            q.put(None)
            return
        data = bytes(buf[:n])
        if data == STOP or lossless:
            q.put(data)  # the stop (and everything, when lossless) waits for room
            if data == STOP:
                return
            continue
        try:
            q.put_nowait(data)
        except queue.Full:
            counts["dropped"] += 1


STOP = pickle.dumps(("stop",))


def main(argv: list[str]) -> int:
    ignore_stop_signals()  # the parent closes the writer in order (see the module's doc)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)-7s %(name)s: %(message)s",
                        datefmt="%H:%M:%S")
    link = Link(socket.socket(fileno=int(argv[0])), argv[1] == "1")
    try:
        init = pickle.loads(sys.stdin.buffer.read())
    except (EOFError, OSError, pickle.UnpicklingError):  # the parent gave up before it was set up
        return 1
    yield_to_loop(int(init.get("niceness", NICENESS)))
    opts = init["opts"]
    try:
        writer = Writer(opts, init["meta"], init["map_bytes"], segment=bool(init.get("segment")))
    except Exception as e:
        log.exception("telemetry writer: could not open its sinks")
        link.send(pickle.dumps(("failed", f"{type(e).__name__}: {e}")), 5.0)
        return 1
    try:
        link.send(pickle.dumps(("ready", None if writer.live is None else writer.live.port)), 5.0)
    except WriterGone:  # the parent gave up on the start: close the files properly
        writer.close()
        return 1
    cpu0 = time.process_time()  # the writer's work from here on (not its start-up's imports)
    q: queue.Queue = queue.Queue(maxsize=max(1, int(opts.queue_size)))
    counts = {"dropped": 0}
    threading.Thread(target=_reader, args=(link, q, bool(opts.lossless), counts), daemon=True,
                     name="telemetry-reader").start()
    while True:
        data = q.get()
        if data is None:  # EOF without a stop: the robot's process died
            if writer.blackbox is not None and len(writer.blackbox):
                writer.dump(PARENT_GONE, writer._last_t)
            writer.close()
            return 0
        item = pickle.loads(data)
        if item[0] == "stop":
            writer.close()
            try:
                link.send(pickle.dumps(("stats", writer.stats(counts["dropped"], time.process_time() - cpu0))), 10.0)
            except WriterGone:
                pass
            return 0
        writer.handle(item)


def writer_init(opts: Any, meta: dict, map_bytes: bytes | None, segment: bool) -> dict:
    """What the child is started with (sent on its stdin)."""
    return {"opts": dataclasses.replace(opts), "meta": dict(meta), "map_bytes": map_bytes,
            "segment": segment, "niceness": NICENESS}


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
