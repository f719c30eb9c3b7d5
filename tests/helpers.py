"""Helpers shared by the hardware-in-the-loop tests (real drivers against emulators)."""

import threading
import time

import numpy as np
import pytest


def wait_for(pred, timeout_s=10.0, what="condition"):
    """A bounded wait on real time for something a driver thread or an emulator does."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.002)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


class Commanding:
    """Commands at 20 Hz from a thread until stopped: the control loop that keeps running."""

    def __init__(self, d, speeds, rate_hz=20.0):
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(d, speeds, 1.0 / rate_hz), daemon=True)

    def _run(self, d, speeds, period):
        while not self._stop.is_set():
            d.command(speeds)
            self._stop.wait(period)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(timeout=5.0)


def last_command_applied(fw, speeds):
    """The MCU has acted on a command of ``speeds`` (stamped with its own clock)."""
    return bool(fw.applied) and fw.applied[-1][2] == tuple(pytest.approx(v) for v in speeds)


def mcu_turned_rad(fw, state_a, state_b):
    """Wheel angles the MCU's own speeds integrate to between the samples it sent as the host's
    states ``state_a`` and ``state_b`` (on its clock), to compare with the host's counts."""
    rows = list(fw.samples)  # (t, sample, counts, speeds)
    index = {counts: i for i, (_, _, counts, _) in enumerate(rows)}  # the last sample with them
    i, j = index[tuple(state_a.encoder_counts)], index[tuple(state_b.encoder_counts)]
    t = np.array([r[0] for r in rows[i:j + 1]])
    w = np.array([r[3] for r in rows[i:j + 1]])
    return np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(t)[:, None], axis=0)
