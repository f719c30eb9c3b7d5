"""Global planning in a child process, so that a replan takes no time from the control loop.

The planner's search loops are compiled and release the GIL, but preparing a grid and turning the
search into a smoothed path with its metrics is Python: in a worker *thread* that part (1-3 ms
per plan on the development machine, ten times that on a Raspberry Pi) holds the interpreter lock
while the loop needs it, and shows as 2-5 ms spikes in whichever stage runs meanwhile. A child
process has its own interpreter.

The child is forked when the worker is made (the planner is already loaded and compiled by then, so
it starts in milliseconds and the plan function needs no pickling). A request carries the grid's
cells (bit-packed) and the plan's arguments, the answer the planner's result or the exception it
raised. The child runs niced (:data:`NICENESS`). Same interface and the same timing rules as :class:`PlanWorker` (results due
``latency_s`` of sim time after the request when ``deterministic``). If the child dies, the
pending plan's outcome is a RuntimeError and the next request forks a new one.

The child dies with its parent, however the parent ends: each side closes the end of the pipe it
does not use, so the child reads EOF as soon as the parent is gone, and on Linux the child also
asks the kernel for SIGKILL when its parent dies (``PR_SET_PDEATHSIG``; the kernel sends it when
the *thread* that forked the child ends, so fork from the thread that lives longest: the main
one). The child ignores the stop signals (SIGINT, SIGTERM, SIGHUP, SIGQUIT): a Ctrl-C or a
systemd stop reaches the whole process group, and the parent, which handles them, decides when
its planner goes (a planner killed first would turn into a failed plan while stopping).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
from multiprocessing.process import BaseProcess
from typing import Any, Callable

import numpy as np

from robotnav.core.sched import ignore_stop_signals, yield_to_loop
from robotnav.maps.grid import OccupancyGrid

log = logging.getLogger(__name__)

NICENESS = 10
"""The child runs at this niceness. At 0, a request's wake-up makes the kernel switch to the child
on the loop's own core (it has slept, so it is owed CPU), holding the loop up by a time slice
(4-9 ms measured on the loaded 2-core machine); at 10 it waits for a free core instead. Niceness
alone does not stop the switch (a sleeper is still owed CPU), so the child also runs under
``SCHED_BATCH`` where Linux has it: a batch task never preempts the loop on waking, and still gets
its (niced) share of the CPU, so the plan is not starved as under ``SCHED_IDLE``. (The request's
``send`` in the cycle: median 5.6 ms niced, 2.4 ms batch too, one mission each at load 9: noisy.)"""


def fork_available() -> bool:
    return "fork" in multiprocessing.get_all_start_methods()


class ProcessPlanWorker:
    def __init__(self, deterministic: bool, latency_s: float,
                 plan_fn: Callable[[Any, tuple, tuple, tuple], Any], niceness: int = NICENESS) -> None:
        self.deterministic = deterministic
        self.niceness = int(niceness)
        self.latency_s = latency_s
        self._plan_fn = plan_fn
        self._ctx = multiprocessing.get_context("fork")
        self._proc: BaseProcess | None = None
        self._conn: multiprocessing.connection.Connection | None = None
        self._pending: tuple[float, Any, BaseException | None] | None = None  # (t, tag, failure)
        self._start()

    def _start(self) -> None:
        parent, child = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(target=_serve, args=(child, self._plan_fn, self.niceness, parent, os.getpid()),
                                 name="planner", daemon=True)
        proc.start()
        child.close()  # the child's end lives in the child only: its death is EOF here
        self._proc, self._conn = proc, parent

    @property
    def busy(self) -> bool:
        return self._pending is not None

    def submit_plan(self, now: float, grid: OccupancyGrid, start, goal, dynamic_obstacles,
                    tag: Any = None) -> bool:
        """Start a plan unless one is already running; returns whether it was started."""
        if self._pending is not None:
            return False
        if self._proc is None or not self._proc.is_alive():
            self._stop_child()
            self._start()
        conn = self._conn
        assert conn is not None  # _start sets it with the process
        try:
            conn.send((_pack_grid(grid), tuple(start), tuple(goal), tuple(dynamic_obstacles)))
        except (OSError, EOFError) as e:  # the child went away; report it as this plan's outcome
            self._pending = (now, tag, RuntimeError(f"planner process unavailable: {e!r}"))
            return True
        self._pending = (now, tag, None)
        return True

    def poll(self, now: float) -> tuple[Any, Any] | None:
        """``(outcome, tag)`` once the result is due, else None (see :class:`PlanWorker`)."""
        if self._pending is None:
            return None
        t_req, tag, failed = self._pending
        if failed is not None:
            if self.deterministic and now < t_req + self.latency_s:
                return None
            self._pending = None
            return failed, tag
        if self.deterministic:
            if now < t_req + self.latency_s:
                return None
            outcome = self._receive(block=True)
        else:
            outcome = self._receive(block=False)
            if outcome is _NOT_YET:
                return None
        self._pending = None
        return outcome, tag

    def wait_due(self, now: float) -> None:
        """Simulation (``deterministic``): if the pending plan is due at ``now``, wait until its
        answer is in the pipe (or the child is gone), without reading it. The simulator calls
        this between cycles: a child slower than ``latency_s`` of compressed simulated time is the
        simulator's wait, which the robot (whose :meth:`poll` never blocks) does not have; the
        answer's unpickling stays in the cycle's :meth:`poll`."""
        if not self.deterministic or self._pending is None:
            return
        t_req, _, failed = self._pending
        conn, proc = self._conn, self._proc
        if failed is not None or now < t_req + self.latency_s or conn is None or proc is None:
            return
        try:
            while not conn.poll(0.5):
                if not proc.is_alive():
                    return
        except (EOFError, OSError):
            return

    def _receive(self, block: bool):
        conn, proc = self._conn, self._proc
        assert conn is not None and proc is not None  # a plan is pending: the child was running
        try:
            while not conn.poll(0.5 if block else 0.0):
                if not block:
                    return _NOT_YET
                if not proc.is_alive():
                    raise EOFError
            return conn.recv()
        except (EOFError, OSError):
            proc.join(timeout=1.0)
            code = proc.exitcode
            self._stop_child()
            return RuntimeError(f"planner process exited (exit code {code})")

    def _stop_child(self) -> None:
        conn, proc = self._conn, self._proc
        self._conn = self._proc = None
        if conn is not None:
            try:
                conn.send(None)
            except (OSError, EOFError, ValueError):
                pass
            conn.close()
        if proc is not None:
            # a plan in progress is not worth waiting for at shutdown: the planner keeps no state
            proc.join(timeout=0.5)
            if proc.is_alive():
                proc.kill()
                proc.join(timeout=2.0)

    def close(self) -> None:
        self._stop_child()
        self._pending = None


_NOT_YET = object()


def _pack_grid(grid: OccupancyGrid) -> tuple:
    """The grid's defining fields, cells bit-packed (its cached fields are left behind)."""
    assert grid.unknown is not None  # OccupancyGrid.__post_init__ fills it
    return (grid.occupied.shape, np.packbits(grid.occupied), np.packbits(grid.unknown), grid.resolution,
            grid.origin, grid.unknown_is_occupied, grid.name)


def _unpack_grid(packed: tuple) -> OccupancyGrid:
    shape, occ, unk, res, origin, unknown_is_occupied, name = packed
    n = int(np.prod(shape))
    return OccupancyGrid(np.unpackbits(occ, count=n).reshape(shape).astype(bool), res, origin,
                         np.unpackbits(unk, count=n).reshape(shape).astype(bool), unknown_is_occupied, name)


PR_SET_PDEATHSIG = 1


def die_with_parent(parent_pid: int) -> bool:
    """Ask the kernel (Linux) to SIGKILL this process when its parent dies; exit at once if the
    parent is already gone. Returns whether the request was made (False off Linux)."""
    ok = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            ok = libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            ok = False
    if os.getppid() != parent_pid:  # the parent died before the request: nobody would tell us
        os._exit(0)
    return ok


def close_inherited_devices(keep: tuple[int, ...] = ()) -> int:
    """Close the character devices (serial ports, ptys, I2C buses) and the device claims
    (``robotnav-*.lock`` files, :mod:`drivers.devlock`) a forked child inherited.

    A fork shares the parent's open file descriptions, flock locks included: a child holding the
    motor MCU's serial port keeps its exclusive lock after the parent closes the port, and the
    parent's reconnect is then refused as "in use by" itself, for as long as the child lives
    (found by hardware in the loop: a link timeout became a robot that never moved again).
    Returns how many were closed; a no-op where ``/proc/self/fd`` does not exist."""
    import stat

    try:
        fds = [int(x) for x in os.listdir("/proc/self/fd")]
    except OSError:
        return 0
    closed = 0
    for fd in fds:
        if fd <= 2 or fd in keep:
            continue
        try:
            if stat.S_ISCHR(os.fstat(fd).st_mode) or _is_device_claim(fd):
                os.close(fd)
                closed += 1
        except OSError:  # the listing's own descriptor, already gone
            pass
    return closed


def _is_device_claim(fd: int) -> bool:
    try:
        name = os.path.basename(os.readlink(f"/proc/self/fd/{fd}"))
    except OSError:
        return False
    return name.startswith("robotnav-") and name.endswith(".lock")


def _serve(conn, plan_fn, niceness: int = 0, parent_end=None, parent_pid: int | None = None) -> None:
    """The child: answer plan requests until told to stop (None) or the parent goes away."""
    # Ctrl-C reaches the whole process group: the parent stops the child, so the child ignores the
    # stop signals instead of dying with a KeyboardInterrupt traceback (see the module's doc)
    ignore_stop_signals()
    if parent_end is not None:
        parent_end.close()  # else the child holds both ends and never sees EOF
    close_inherited_devices(keep=(conn.fileno(),))
    if parent_pid is not None:
        die_with_parent(parent_pid)
    if niceness:
        yield_to_loop(niceness)
    while True:
        try:
            req = conn.recv()
        except (EOFError, OSError):
            return
        if req is None:
            return
        packed, start, goal, dyn = req
        try:
            out = plan_fn(_unpack_grid(packed), start, goal, dyn)
        except Exception as e:  # handed to the navigator as a value: NoPath, StartOccupied, ...
            out = e
        try:
            conn.send(out)
        except (EOFError, OSError):
            return
        except Exception as e:  # the result does not pickle: say so instead of hanging the parent
            conn.send(RuntimeError(f"planner result could not be sent back: {e!r}"))
