"""Helper processes that yield the CPU to the control loop.

The planner child and the telemetry writer run at a positive niceness and, on Linux, under the
``SCHED_BATCH`` policy: a niced task is still owed CPU, and its wake-up (a plan request, a snapshot
sent) can make the kernel switch to it at once on the sending core, in the middle of the loop's
cycle; a batch task never preempts a running task on waking, and keeps its CPU share (it runs when
the loop sleeps or at the next scheduler tick). ``SCHED_IDLE`` would starve it on a busy Pi.
"""

from __future__ import annotations

import os
import signal

#: the signals that stop a robotnav process (:mod:`robotnav.runtime.lifecycle`), and that a helper
#: child leaves to its parent
STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)


def ignore_stop_signals() -> None:
    """In a helper child: ignore the stop signals. Ctrl-C reaches the whole process group and a
    service manager may signal every process of the unit; the parent stops its children in order."""
    for s in STOP_SIGNALS:
        signal.signal(s, signal.SIG_IGN)


def yield_to_loop(niceness: int) -> bool:
    """Lower this process's priority by ``niceness`` and put it under ``SCHED_BATCH``; call it
    before starting threads. Returns whether the batch policy was set (False where the platform
    has none or refuses it); neither failure is an error."""
    if niceness:
        try:
            os.nice(niceness)
        except OSError:
            pass
    policy = getattr(os, "SCHED_BATCH", None)
    if policy is None:
        return False
    try:
        os.sched_setscheduler(0, policy, os.sched_param(0))
    except OSError:
        return False
    return True
