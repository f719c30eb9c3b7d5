"""Helpers shared by the hardware-in-the-loop tests (real drivers against emulators)."""

import time


def wait_for(pred, timeout_s=3.0, what="condition"):
    """A bounded wait on real time for something a driver thread or an emulator does."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.002)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
