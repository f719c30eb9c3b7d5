"""Benchmark: the lidar driver's CPU cost, as % of one core, against rplidar-roboticia's own loop.

Both read the same emulated RPLidar (``python -m drivers.lidar.emulator``, run as a separate process
so its own CPU is not counted) on a pseudo-terminal at 115200 baud, 10 Hz:

* 2000 samples/s in standard SCAN mode (5-byte packets), and
* 4000 samples/s in EXPRESS_SCAN mode (84-byte capsules).

Baseline: the library's ``iter_scans()`` (its per-sample generator with the 1 ms sleep-poll in
``_read_response``), with only its DTR call skipped (a pty has no DTR). Driver: ``RPLidarBackend``
(a blocking, coalesced chunk read and numpy decoding in its reader thread). Each is measured as
process CPU time over a fixed wall-clock window after the first revolution, alternating baseline
and driver, and the medians of the repeats are reported with their ratio and the load average.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import threading
import time
from typing import Any, Callable, Literal

import rplidar

from drivers.base import DriverDeps
from drivers.lidar.rplidar_backend import RPLidarBackend
from robotnav.core.clock import MonotonicClock


class _LibraryOnPty(rplidar.RPLidar):
    """The library as it is, minus ``setDTR`` (which raises OSError(25) on a pty)."""

    def start_motor(self):
        self._set_pwm(self._motor_speed)
        self.motor_running = True

    def stop_motor(self):
        self._set_pwm(0)
        self.motor_running = False


def _spawn_emulator() -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, "-m", "drivers.lidar.emulator", "--rotation-hz", "10",
                             "--standard-sps", "2000", "--express-sps", "4000"],
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None  # stdout=PIPE
    path = proc.stdout.readline().strip()
    if not path:
        proc.kill()
        raise RuntimeError("the lidar emulator did not start")
    return proc, path


def _measure(start, stop, revolutions, seconds: float) -> tuple[float, float]:
    """(% of one core, revolutions/s) of the work started by ``start`` over ``seconds``."""
    start()
    try:
        deadline = time.monotonic() + 5.0
        while revolutions() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        if revolutions() < 1:
            raise RuntimeError("no revolution from the emulator within 5 s")
        c0, w0, r0 = time.process_time(), time.perf_counter(), revolutions()
        time.sleep(seconds)
        c1, w1, r1 = time.process_time(), time.perf_counter(), revolutions()
    finally:
        stop()
    return 100.0 * (c1 - c0) / (w1 - w0), (r1 - r0) / (w1 - w0)


Run = tuple[Callable[[], None], Callable[[], None], Callable[[], int]]  # start, stop, revolutions


def _library_run(path: str, scan_type: str) -> Run:
    state: dict[str, Any] = {"revs": 0, "stop": threading.Event(), "thread": None, "error": None}

    def work():
        lidar = _LibraryOnPty(path, timeout=1)
        try:
            for _ in lidar.iter_scans(scan_type=scan_type):
                state["revs"] += 1
                if state["stop"].is_set():
                    break
        except Exception as e:  # the baseline's own failures are reported, not hidden
            state["error"] = e
        finally:
            try:
                lidar.stop()
                lidar.stop_motor()
            finally:
                lidar.disconnect()

    def start():
        state["thread"] = threading.Thread(target=work, daemon=True)
        state["thread"].start()

    def stop():
        state["stop"].set()
        state["thread"].join(timeout=5.0)
        if state["error"] is not None:
            print(f"  (library loop ended with {type(state['error']).__name__}: {state['error']})")

    return start, stop, lambda: state["revs"]


def _driver_run(path: str, mode: str) -> Run:
    scan_mode: Literal["standard", "express"] = "express" if mode == "express" else "standard"
    b = RPLidarBackend(RPLidarBackend.Params(port=path, scan_mode=scan_mode), DriverDeps(MonotonicClock()))
    return b.open, b.close, lambda: b.counters().get("scans", 0)


def run(quick: bool) -> dict:
    repeat, seconds = (1, 2.0) if quick else (3, 4.0)
    load0 = os.getloadavg()
    proc, path = _spawn_emulator()
    results: dict[str, Any] = {}
    try:
        for sps, mode, lib_type in ((2000, "standard", "normal"), (4000, "express", "express")):
            lib, drv = [], []
            for _ in range(repeat):
                lib.append(_measure(*_library_run(path, lib_type), seconds))
                drv.append(_measure(*_driver_run(path, mode), seconds))
            lib_cpu = statistics.median(x[0] for x in lib)
            drv_cpu = statistics.median(x[0] for x in drv)
            results[f"{sps}sps_{mode}"] = {
                "samples_per_s": sps, "mode": mode,
                "library_cpu_pct": round(lib_cpu, 2), "driver_cpu_pct": round(drv_cpu, 2),
                "ratio": round(lib_cpu / drv_cpu, 2) if drv_cpu > 0 else None,
                "library_rev_per_s": round(statistics.median(x[1] for x in lib), 2),
                "driver_rev_per_s": round(statistics.median(x[1] for x in drv), 2),
                "library_runs_cpu_pct": [round(x[0], 2) for x in lib],
                "driver_runs_cpu_pct": [round(x[0], 2) for x in drv],
            }
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
    load1 = os.getloadavg()
    print(f"lidar driver CPU, % of one core (median of {repeat} x {seconds:g} s; "
          f"load average {load0[0]:.2f} -> {load1[0]:.2f} on {os.cpu_count()} cores)")
    print(f"{'samples/s':>9} {'mode':>9} {'library':>9} {'driver':>9} {'ratio':>7} {'lib rev/s':>10} {'drv rev/s':>10}")
    for r in results.values():
        print(f"{r['samples_per_s']:>9} {r['mode']:>9} {r['library_cpu_pct']:>8.2f}% {r['driver_cpu_pct']:>8.2f}% "
              f"{r['ratio'] if r['ratio'] is not None else float('nan'):>6.2f}x "
              f"{r['library_rev_per_s']:>10.2f} {r['driver_rev_per_s']:>10.2f}")
    results["load_average"] = {"before": round(load0[0], 2), "after": round(load1[0], 2)}
    results["repeat"], results["seconds"] = repeat, seconds
    return results
