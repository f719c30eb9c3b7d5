"""The service's socket: a Unix stream socket (mode 0660) speaking JSON lines
(:mod:`robotnav.runtime.protocol`), an accept thread and one thread per client, and the book of
goals and their outcomes that ``wait`` reads. A client thread never touches the stack: it hands
each request to ``submit`` (a future the control loop completes between cycles) and writes the
reply back; every thread is joined on :meth:`RequestServer.close`.
"""

from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import errno
import logging
import os
import pathlib
import selectors
import socket
import stat
import threading
from typing import Callable

from robotnav.core.errors import UsageError
from robotnav.navigation.navigator import Goal
from robotnav.runtime import protocol

log = logging.getLogger(__name__)


# ------------------------------------------------------------------------------------------------
# goals and their outcomes, shared between the loop and the client threads
@dataclasses.dataclass
class Task:
    id: int
    goals: tuple[Goal, ...]
    loop: bool
    outcome: str = ""      # "", reached, failed, cancelled
    reason: str = ""

    def as_dict(self) -> dict:
        return {"id": self.id, "waypoints": [[g.x, g.y, g.yaw] for g in self.goals], "loop": self.loop,
                "outcome": self.outcome or None, "reason": self.reason}


class GoalBook:
    """Goal ids and outcomes; ``wait`` blocks a client thread until a goal has ended. Keeps the
    last :attr:`KEEP` ended goals (bounded)."""

    KEEP = 64

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._next_id = 1
        self._active: Task | None = None
        self._ended: collections.OrderedDict[int, Task] = collections.OrderedDict()
        self._closed = False

    def start(self, goals: tuple[Goal, ...], loop: bool) -> Task:
        with self._cond:
            task = Task(self._next_id, goals, loop)
            self._next_id += 1
            self._active = task
            return task

    def end(self, task: Task, outcome: str, reason: str) -> None:
        with self._cond:
            task.outcome, task.reason = outcome, reason
            if self._active is task:
                self._active = None
            self._ended[task.id] = task
            while len(self._ended) > self.KEEP:
                self._ended.popitem(last=False)
            self._cond.notify_all()

    @property
    def active(self) -> Task | None:
        with self._cond:
            return self._active

    def last_ended(self) -> Task | None:
        with self._cond:
            return next(reversed(self._ended.values()), None)

    def wait(self, goal_id: int, timeout_s: float | None = None) -> Task | None:
        """The ended task, or None if the service closes (or ``timeout_s`` passes) first.
        Raises KeyError for an id that was never issued or is forgotten."""
        with self._cond:
            known = goal_id in self._ended or (self._active is not None and self._active.id == goal_id)
            if not known:
                raise KeyError(goal_id)
            self._cond.wait_for(lambda: goal_id in self._ended or self._closed, timeout_s)
            return self._ended.get(goal_id)

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


# ------------------------------------------------------------------------------------------------
# the socket
class RequestServer:
    """A Unix stream socket (mode 0660), JSON lines, a thread per client (at most ``max_clients``).
    Requests go to ``submit`` (returns a future the loop completes); ``wait`` goes to the book."""

    def __init__(self, path: pathlib.Path, submit: Callable[[dict], concurrent.futures.Future],
                 book: GoalBook, *, max_clients: int = 16, reply_timeout_s: float = 5.0,
                 idle_timeout_s: float = 600.0) -> None:
        self.path = pathlib.Path(path)
        self.submit = submit
        self.book = book
        self.max_clients = max_clients
        self.reply_timeout_s = reply_timeout_s
        self.idle_timeout_s = idle_timeout_s
        self._listener: socket.socket | None = None
        self._wake_r, self._wake_w = socket.socketpair()
        self._stop = threading.Event()
        self._accept_thread: threading.Thread | None = None
        self._clients: dict[threading.Thread, socket.socket] = {}
        self._lock = threading.Lock()

    # lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        self._prepare_path()
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM | socket.SOCK_CLOEXEC)
        try:
            s.bind(str(self.path))
            os.chmod(self.path, 0o660)  # before listen(): nobody can connect in between
            s.listen(16)
        except OSError as e:
            s.close()
            raise UsageError(f"--socket: cannot listen on {self.path}: {e.strerror}") from None
        s.setblocking(False)
        self._listener = s
        self._accept_thread = threading.Thread(target=self._accept_loop, name="socket-accept", daemon=True)
        self._accept_thread.start()
        log.info("listening on %s", self.path)

    def _prepare_path(self) -> None:
        parent = self.path.parent
        if not parent.exists():
            parent.mkdir(mode=0o750, parents=True)
        elif str(parent).startswith("/tmp/robotnav-"):  # our own fallback directory: must be ours
            st = parent.lstat()
            if stat.S_ISLNK(st.st_mode) or st.st_uid != os.getuid():
                raise UsageError(f"--socket: {parent} is not a directory owned by this user")
        if self.path.exists() or self.path.is_symlink():
            if not stat.S_ISSOCK(self.path.lstat().st_mode):
                raise UsageError(f"--socket: {self.path} exists and is not a socket")
            probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                probe.connect(str(self.path))
            except OSError:
                self.path.unlink()  # a socket left behind by a service that is gone
            else:
                raise UsageError(f"--socket: another service answers on {self.path}")
            finally:
                probe.close()

    def close(self) -> None:
        """Stop accepting, disconnect every client, join every thread, remove the socket file."""
        self._stop.set()
        self.book.close()
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        if self._accept_thread is not None:
            self._accept_thread.join()
        with self._lock:
            clients = dict(self._clients)
        for conn in clients.values():
            try:
                conn.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        for t in clients:
            t.join()
        if self._listener is not None:
            self._listener.close()
            try:
                self.path.unlink()
            except FileNotFoundError:
                pass
        self._wake_r.close()
        self._wake_w.close()

    # threads --------------------------------------------------------------------------------
    def _accept_loop(self) -> None:
        assert self._listener is not None
        with selectors.DefaultSelector() as sel:
            sel.register(self._listener, selectors.EVENT_READ)
            sel.register(self._wake_r, selectors.EVENT_READ)
            while not self._stop.is_set():
                for key, _ in sel.select():
                    if key.fileobj is self._wake_r or self._stop.is_set():
                        return
                    try:
                        conn, _addr = self._listener.accept()
                    except (BlockingIOError, InterruptedError):
                        continue
                    except OSError as e:
                        if e.errno in (errno.EMFILE, errno.ENFILE):
                            log.warning("socket: cannot accept a client: %s", e)
                            continue
                        raise
                    self._admit(conn)

    def _admit(self, conn: socket.socket) -> None:
        conn.setblocking(True)
        with self._lock:
            self._reap_locked()
            if len(self._clients) >= self.max_clients:
                _send_quietly(conn, protocol.error("busy", f"too many clients (at most {self.max_clients})"))
                conn.close()
                return
            t = threading.Thread(target=self._serve_client, args=(conn,), name="socket-client", daemon=True)
            self._clients[t] = conn
        t.start()

    def _reap_locked(self) -> None:
        for t in [t for t in self._clients if not t.is_alive() and t.ident is not None]:
            t.join()
            del self._clients[t]

    def _serve_client(self, conn: socket.socket) -> None:
        conn.settimeout(self.idle_timeout_s)
        try:
            with conn, conn.makefile("rb") as f:
                while not self._stop.is_set():
                    line = f.readline(protocol.MAX_LINE_BYTES + 1)
                    if not line:
                        return  # the client hung up (possibly mid-request)
                    if len(line) > protocol.MAX_LINE_BYTES:
                        _send_quietly(conn, protocol.error(
                            "bad_request", f"request longer than {protocol.MAX_LINE_BYTES} bytes"))
                        return
                    if not line.strip():
                        continue
                    conn.sendall(protocol.encode(self._answer(line)))
        except (OSError, ValueError):  # reset, timed out, shut down by close()
            return

    def _answer(self, line: bytes) -> dict:
        try:
            req = protocol.decode(line)
        except protocol.ProtocolError as e:
            return protocol.error("bad_request", str(e))
        reply = self._reply_to(req)
        if "id" in req:
            reply["id"] = req["id"]
        return reply

    def _reply_to(self, req: dict) -> dict:
        cmd = req.get("cmd")
        if cmd not in protocol.COMMANDS:
            known = ", ".join(protocol.COMMANDS)
            return protocol.error("bad_request", f"unknown command {cmd!r} (known: {known})")
        if cmd == "wait":
            goal_id = req.get("goal_id")
            if not isinstance(goal_id, int) or isinstance(goal_id, bool):
                return protocol.error("bad_request", "wait: goal_id: expected an integer")
            try:
                task = self.book.wait(goal_id)
            except KeyError:
                return protocol.error("bad_request", f"wait: no goal {goal_id}")
            if task is None:
                return protocol.error("unavailable", "the service is stopping")
            return {"ok": True, "goal": task.as_dict()}
        fut = self.submit(req)
        try:
            return fut.result(timeout=self.reply_timeout_s)
        except concurrent.futures.TimeoutError:
            fut.cancel()
            return protocol.error("busy", f"the control loop did not answer within {self.reply_timeout_s:g} s")
        except concurrent.futures.CancelledError:
            return protocol.error("unavailable", "the service is stopping")


def _send_quietly(conn: socket.socket, obj: dict) -> None:
    try:
        conn.sendall(protocol.encode(obj))
    except OSError:
        pass
