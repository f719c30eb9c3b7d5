"""One way out for a robot process: every stop signal, at any moment of its life, and every error.

``robotnav run`` (and any long-running command that drives hardware) wraps its whole body in a
:class:`Lifecycle`::

    with Lifecycle("robotnav run", hard_exit_after_s=1.5) as lc:
        stack = build_stack(...)                 # start-up: a stop signal unwinds it at once
        lc.closing(stack.close, "planner")       # closed last
        for name, d in (("motors", m), ("imu", i), ("lidar", l)):
            lc.closing(d.close, name)            # registered before opening: a half-open one too
            d.open()
        lc.on_stop(stack.stop_motors)            # the very first thing any stop does
        lc.running()                             # from here a signal wakes the loop instead
        ControlLoop(clock, stack, rate_hz, stop=lc.stop, freeze_gc=True).run()
    return lc.exit_status                        # reached when start-up was stopped: 0

What it guarantees:

* **Signals**: SIGINT, SIGTERM, SIGHUP and SIGQUIT (:data:`STOP_SIGNALS`) all take the same path.
  During start-up (config, imports, numba, forking the planner, opening drivers) the handler
  raises :class:`StopRequested` in the main thread, which unwinds start-up like a Ctrl-C would and
  is swallowed by the ``with`` (exit status 0). Python drops an exception raised where it cannot
  propagate (a weakref callback of the import machinery, a ``__del__``) and reports it as
  "Exception ignored": the lifecycle catches that report for its own exception, says nothing, and
  has the guard thread deliver the signal to the main thread once more, so start-up still unwinds
  at once. Once :meth:`Lifecycle.running` was called, the
  handler only sets :attr:`Lifecycle.stop`, a :class:`StopFlag` the control loop sleeps on, so the
  loop ends after the current cycle however slow its rate.
* **Motors first**: the callbacks given to :meth:`Lifecycle.on_stop` run once, as soon as a stop
  is requested, from a guard thread (not from the signal handler, which could interrupt the main
  thread inside the very lock a STOP frame needs), and again never. ``__exit__`` waits for them.
  The guard is woken by the C-level signal handler itself (``signal.set_wakeup_fd``), so the STOP
  does not wait for the main thread to come back from a long computation to run Python handlers.
* **Then the rest, in reverse**: the callbacks given to :meth:`Lifecycle.closing` run in reverse
  order of registration, each one's failure logged and the others still run.
* **Why**: one line when the stop is asked for (``SIGTERM: stopping``), one at the end
  (``stopped (SIGTERM): ...``); the command logs its own start.
* **An exception** anywhere takes the same path and then propagates (the CLI exits 1, or the
  typed error's status).
* **A bounded exit**: with ``hard_exit_after_s``, if closing has not finished that long after the
  stop was requested, the guard thread logs what was still closing and ends the process with
  ``os._exit`` (status 0 after a signal, 1 after an error). The motors were stopped first. With
  ``exit_on_signal``, once the shutdown path has run after a stop signal, the process ends at once
  (``os._exit(0)``, logs flushed): the interpreter's own teardown (0.5-2 s with numba loaded, on a
  loaded machine) is not worth the wait. Only a stop signal does this: a normal end or an error
  returns to the caller (the CLI prints the error's one line).

The planner child (:mod:`robotnav.navigation.plan_process`) ignores the stop signals and dies
with its parent, so the parent's shutdown is the only one.
"""

from __future__ import annotations

import logging
import os
import select
import signal
import sys
import threading
import time
from types import FrameType, TracebackType
from typing import Callable

from robotnav.core.sched import STOP_SIGNALS

log = logging.getLogger(__name__)


def process_age_s() -> float | None:
    """Seconds since this process was created (Linux ``/proc``; None where there is none)."""
    try:
        with open("/proc/self/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        started = int(fields[19]) / os.sysconf("SC_CLK_TCK")  # starttime: clock ticks after boot
        return max(0.0, time.clock_gettime(time.CLOCK_BOOTTIME) - started)
    except (OSError, ValueError, IndexError, AttributeError):
        return None



class StopRequested(BaseException):
    """A stop signal arrived during start-up (raised in the main thread by the handler).

    A BaseException, like KeyboardInterrupt, so that ``except Exception`` in start-up code does not
    swallow it; :class:`Lifecycle` does, after the shutdown path ran.
    """

    def __init__(self, signame: str) -> None:
        super().__init__(signame)
        self.signame = signame


class StopFlag:
    """A one-shot event that a signal handler may set.

    ``set()`` takes no lock (a handler interrupting a ``threading.Event`` method in the same thread
    could deadlock on the event's own lock): it stores a flag and writes one byte to a pipe.
    ``wait(timeout)`` selects on that pipe, so a waiter wakes at once from any thread or handler.
    Once set it stays set (the byte is never read). The ``set``/``is_set``/``wait`` subset of
    ``threading.Event``, so a ControlLoop or a clock takes either.
    """

    def __init__(self) -> None:
        self._r, self._w = os.pipe()
        os.set_blocking(self._w, False)
        self._set = False
        self.reason = ""

    def set(self, reason: str = "") -> None:
        if self._set:
            return
        self.reason = reason
        self._set = True
        try:
            os.write(self._w, b"!")
        except OSError:  # closed, or (never: one byte) full
            pass

    def is_set(self) -> bool:
        return self._set

    def wait(self, timeout: float | None = None) -> bool:
        if self._set:
            return True
        if timeout is not None and timeout <= 0:
            return False
        try:
            select.select([self._r], [], [], timeout)
        except (OSError, ValueError):  # closed under us: treat as set-or-timeout
            pass
        return self._set

    def close(self) -> None:
        for fd in (self._r, self._w):
            try:
                os.close(fd)
            except OSError:
                pass
        self._r = self._w = -1


class Lifecycle:
    """The shutdown path of one process (see the module's docstring). Use from the main thread."""

    def __init__(self, name: str, *, hard_exit_after_s: float | None = None, exit_on_signal: bool = False,
                 signals: tuple[signal.Signals, ...] = STOP_SIGNALS,
                 logger: logging.Logger | None = None) -> None:
        if hard_exit_after_s is not None and not hard_exit_after_s > 0:
            raise ValueError("hard_exit_after_s must be > 0")
        self.name = name
        self.hard_exit_after_s = hard_exit_after_s
        self.exit_on_signal = exit_on_signal
        self.signals = tuple(signals)
        self.log = logger or log
        self.stop = StopFlag()
        self.signal_name: str | None = None  # the first stop signal received
        self.why = ""  # why the process stopped, once it did
        self.failed = False
        self._phase = "idle"  # idle → starting → running → stopping
        self._closers: list[tuple[str, Callable[[], object]]] = []
        self._stoppers: list[Callable[[], object]] = []
        self._stoppers_lock = threading.Lock()
        self._stoppers_ran = False
        self._stop_requested_at: float | None = None
        self._closing_now = ""
        self._done = threading.Event()
        self._guard: threading.Thread | None = None
        self._old_handlers: dict[signal.Signals, object] = {}
        self._wake_r, self._wake_w = os.pipe()  # written by the C signal handler (set_wakeup_fd)
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._old_wakeup_fd = -1
        self._seen: list[str] = []  # stop signals, in the order the Python handler saw them
        self._lost = threading.Event()  # a StopRequested was raised where Python drops it
        self._redeliver = False         # the next handler call is the guard's re-delivery
        self._in_exit = False
        self._old_unraisablehook = sys.unraisablehook

    # setup -----------------------------------------------------------------------------------
    def __enter__(self) -> Lifecycle:
        if threading.current_thread() is not threading.main_thread():
            raise RuntimeError("Lifecycle must be entered from the main thread (signal handlers)")
        self._phase = "starting"
        for s in self.signals:
            self._old_handlers[s] = signal.signal(s, self._on_signal)
        self._old_wakeup_fd = signal.set_wakeup_fd(self._wake_w, warn_on_full_buffer=False)
        self._old_unraisablehook = sys.unraisablehook
        sys.unraisablehook = self._unraisable
        self._guard = threading.Thread(target=self._guard_run, name="lifecycle-guard", daemon=True)
        self._guard.start()
        return self

    def closing(self, fn: Callable[[], object], what: str) -> None:
        """Run ``fn`` at shutdown, after the stop callbacks, in reverse order of registration."""
        self._closers.append((what, fn))

    def on_stop(self, fn: Callable[[], object]) -> None:
        """Run ``fn`` first when a stop is requested (stop the motors): once, from the guard
        thread, while the main thread finishes its cycle."""
        with self._stoppers_lock:
            self._stoppers.append(fn)
            late = self._stoppers_ran
        if late:  # the stop came before this was registered: do it now
            self._call_stopper(fn)

    def running(self) -> None:
        """Start-up is over: from now on a stop signal sets :attr:`stop` and wakes its waiters.

        Logs how long the start took, from the process's creation (interpreter start and imports
        included) to here, where the first control cycle follows."""
        if self._phase == "starting":
            self._phase = "running"
            age = process_age_s()
            if age is not None:
                self.log.info("%s: running, %.2f s after the process started", self.name, age)

    @property
    def phase(self) -> str:
        return self._phase

    @property
    def exit_status(self) -> int:
        """0 after a stop signal or a clean end, 1 after an error."""
        return 1 if self.failed else 0

    # signals ---------------------------------------------------------------------------------
    def _request(self, name: str) -> None:
        """Record the first stop signal and set the flag (from the handler or the guard)."""
        if self.signal_name is None and not self.stop.is_set():
            self.signal_name = name
            self._stop_requested_at = time.monotonic()
            self.stop.set(f"{name} during start-up" if self._phase == "starting" else name)

    def _on_signal(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        if self._redeliver:  # the guard's second delivery of a signal whose raise was dropped
            self._redeliver = False
            if not self._in_exit:
                raise StopRequested(name)
            return
        self._seen.append(name)
        if len(self._seen) > 1 or self._phase == "stopping":
            return  # already on the way out
        self._request(name)
        if self._phase == "starting":
            self._phase = "stopping"
            raise StopRequested(name)

    def _unraisable(self, unraisable: "sys.UnraisableHookArgs") -> None:
        """Python dropped an exception it could not propagate: ours means start-up goes on
        unaware of the stop, so the guard delivers the signal again; others are reported as usual."""
        if isinstance(unraisable.exc_value, StopRequested):
            self._lost.set()
            return
        self._old_unraisablehook(unraisable)

    def _redeliver_lost(self, deadline: float | None) -> bool:
        """Until closing is done (True) or ``deadline`` (False): whenever the handler's
        StopRequested was dropped before start-up unwound, deliver the signal to the main thread
        again (the handler raises once more, now in ordinary code)."""
        while True:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return self._done.is_set()
            if self._done.wait(0.02 if left is None else min(0.02, left)):
                return True
            if self._lost.is_set() and not self._in_exit and self.signal_name is not None:
                self._lost.clear()
                self._redeliver = True
                ident = threading.main_thread().ident
                if ident is not None:
                    signal.pthread_kill(ident, signal.Signals[self.signal_name])

    # the guard thread ------------------------------------------------------------------------
    def _wait_for_stop(self) -> None:
        """Until the flag is set, or a byte from the C signal handler names one of our signals."""
        ours = {int(s) for s in self.signals}
        while not self.stop.is_set():
            try:
                ready, _, _ = select.select([self._wake_r, self.stop._r], [], [])
            except (OSError, ValueError):
                return
            if self._wake_r in ready:
                try:
                    data = os.read(self._wake_r, 64)
                except OSError:
                    data = b""
                for b in data:
                    if b in ours:
                        self._request(signal.Signals(b).name)
                        break

    def _guard_run(self) -> None:
        self._wait_for_stop()
        if self._done.is_set():
            return
        if self._stop_requested_at is None:
            self._stop_requested_at = time.monotonic()
        self._run_stoppers()
        deadline = None if self.hard_exit_after_s is None else self._stop_requested_at + self.hard_exit_after_s
        if self._redeliver_lost(deadline) or deadline is None:
            return
        status = 1 if self.failed else 0
        self.log.error("%s: still closing (%s) %.1f s after the stop was asked for: exiting now (status %d)",
                       self.name, self._closing_now or "start-up", self.hard_exit_after_s, status)
        _flush_logs()
        os._exit(status)

    def _run_stoppers(self) -> None:
        """Run the stop callbacks once; a second caller waits until the first has run them. The
        one that runs them logs the stop signal, if one came."""
        with self._stoppers_lock:
            if self._stoppers_ran:
                return
            self._stoppers_ran = True
            for fn in self._stoppers:
                self._call_stopper(fn)
            if self.signal_name is not None and self._stop_requested_at is not None:
                self.log.info("%s: stopping%s (%d stop callback%s done %.1f ms after the signal)",
                              self.signal_name, " during start-up" if "start-up" in self.stop.reason else "",
                              len(self._stoppers), "" if len(self._stoppers) == 1 else "s",
                              (time.monotonic() - self._stop_requested_at) * 1e3)

    def _call_stopper(self, fn: Callable[[], object]) -> None:
        try:
            fn()
        except Exception:
            self.log.exception("%s: a stop callback failed", self.name)

    # shutdown --------------------------------------------------------------------------------
    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> bool:
        stopped_in_startup = exc_type is not None and issubclass(exc_type, StopRequested)
        self._in_exit = True
        self._phase = "stopping"
        if exc_type is None or stopped_in_startup:
            self.why = self.stop.reason or self.signal_name or "finished"
        else:
            self.failed = True
            self.why = f"error: {exc_type.__name__}: {exc}".replace("\n", " ")
        # an input error before anything was made is the CLI's one line, not a shutdown to report
        quiet = not self._closers and self.signal_name is None
        level = logging.DEBUG if quiet else logging.INFO
        if self.failed:
            self.log.log(level if quiet else logging.ERROR, "%s: stopping after an %s", self.name, self.why)
        self.stop.set(self.why)  # wakes the guard (and anything sleeping on the flag)
        t0 = time.monotonic()
        self._run_stoppers()  # motors first; waits if the guard is doing it
        for what, fn in reversed(self._closers):
            self._closing_now = what
            try:
                fn()
            except Exception:
                self.log.exception("%s: closing %s failed", self.name, what)
        self._closing_now = ""
        took = time.monotonic() - t0
        since = "" if self._stop_requested_at is None else \
            f", {time.monotonic() - self._stop_requested_at:.2f} s after the stop was asked for"
        also = f"; also received {', '.join(self._seen[1:])}" if len(self._seen) > 1 else ""
        stopped = f"{len(self._stoppers)} stop callback{'' if len(self._stoppers) == 1 else 's'} run, "
        self.log.log(level, "%s: stopped (%s): %s%d closed in %.2f s%s%s", self.name, self.why, stopped,
                     len(self._closers), took, since, also)
        self._done.set()
        if self._guard is not None:
            self.stop.set()
            self._guard.join(timeout=1.0)
            self._guard = None
        if self.exit_on_signal and self.signal_name is not None:
            _flush_logs()
            os._exit(0)
        signal.set_wakeup_fd(self._old_wakeup_fd)
        if sys.unraisablehook == self._unraisable:
            sys.unraisablehook = self._old_unraisablehook
        for s, h in self._old_handlers.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)  # type: ignore[arg-type]
        self._old_handlers.clear()
        self.stop.close()
        for fd in (self._wake_r, self._wake_w):
            os.close(fd)
        return stopped_in_startup


def _flush_logs() -> None:
    for h in logging.getLogger().handlers:
        try:
            h.flush()
        except Exception:  # a handler that cannot flush must not keep the process alive
            pass
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:
            pass
