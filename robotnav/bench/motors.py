"""``robotnav bench motors``: CPU cost of the serial motor driver at 100 Hz wheel state + 20 Hz commands.

The real McuSerial driver talks to the MCU emulator over a pty paced like the UART. Measured per
run: the CPU time of the driver's own thread (reader + heartbeat, from its thread CPU clock) plus
that of the calling thread inside ``command()`` / ``latest_state()`` / ``health()``, as % of one
core over the run's wall time. The emulator's own thread is measured the same way and reported
separately (it is the "hardware", not the driver). Baseline in the same run: a bare pyserial reader
that only drains the same byte stream (the floor any serial driver pays); the ratio is driver/bare.
"""

from __future__ import annotations

import os
import statistics
import threading
import time
from typing import Any

import numpy as np

from drivers.base import DriverDeps
from drivers.motors.emulator import McuFirmware, SerialEmulator
from drivers.motors.mcu_serial import McuSerial
from firmware_proto.link import cpu_seconds
from robotnav.core.clock import MonotonicClock


def _driver_run(baud: int, duration_s: float) -> dict:
    with SerialEmulator(McuFirmware(), baud=baud) as emu:
        d = McuSerial(McuSerial.Params(port=emu.path, baud=baud), DriverDeps(MonotonicClock(), counts_per_rev=1320))
        with d:
            time.sleep(0.3)
            states0 = d.counters().get("states", 0)
            drv0, emu0, t0 = d.cpu_seconds(), emu.cpu_seconds(), time.perf_counter()
            caller = 0.0
            k = 0
            next_t = time.monotonic()
            while time.perf_counter() - t0 < duration_s:
                c = time.thread_time()
                d.command(np.array([1.0, -1.0, 0.5, -0.5]) * (1 + 0.01 * (k % 10)))
                d.latest_state()
                d.health()
                caller += time.thread_time() - c
                k += 1
                next_t += 0.05
                time.sleep(max(0.0, next_t - time.monotonic()))
            wall = time.perf_counter() - t0
            drv, em = d.cpu_seconds() - drv0, emu.cpu_seconds() - emu0
            states = d.counters().get("states", 0) - states0
            errors = sum(v for key, v in d.counters().items() if key.endswith("_errors"))
    return {"driver_pct": 100.0 * (drv + caller) / wall, "driver_thread_pct": 100.0 * drv / wall,
            "caller_pct": 100.0 * caller / wall, "emulator_pct": 100.0 * em / wall,
            "state_hz": states / wall, "command_hz": k / wall, "frame_errors": errors}


def _bare_run(baud: int, duration_s: float) -> dict:
    import serial

    with SerialEmulator(McuFirmware(), baud=baud) as emu:
        ser = serial.Serial(emu.path, baud, timeout=0.01)
        stop = threading.Event()
        nbytes = [0]

        def drain():
            while not stop.is_set():
                nbytes[0] += len(ser.read(max(1, ser.in_waiting)))

        th = threading.Thread(target=drain, name="bare-reader")
        th.start()
        time.sleep(0.3)
        c0, t0 = cpu_seconds(th), time.perf_counter()
        time.sleep(duration_s)
        c1, wall = cpu_seconds(th), time.perf_counter() - t0
        stop.set()
        th.join()
        ser.close()
    if c0 is None or c1 is None:
        raise RuntimeError("no per-thread CPU clock on this system")
    return {"bare_pct": 100.0 * (c1 - c0) / wall}


def run(quick: bool) -> dict:
    duration, repeats = (2.0, 1) if quick else (5.0, 3)
    load = os.getloadavg()
    print(f"load average at start: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} on {os.cpu_count()} cores")
    results: dict[str, Any] = {"load_avg_1m": load[0], "duration_s": duration, "repeats": repeats}
    print(f"{'baud':>9} {'driver %':>9} {'(thread':>8} {'caller)':>8} {'bare %':>7} {'ratio':>6} "
          f"{'emulator %':>10} {'state Hz':>9} {'cmd Hz':>7} {'errors':>6}")
    for baud in (115200, 1_000_000):
        runs = [_driver_run(baud, duration) for _ in range(repeats)]
        bare = [_bare_run(baud, duration)["bare_pct"] for _ in range(repeats)]
        med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
        med["bare_pct"] = statistics.median(bare)
        med["ratio_vs_bare"] = med["driver_pct"] / med["bare_pct"] if med["bare_pct"] > 0 else float("nan")
        results[str(baud)] = med
        print(f"{baud:>9} {med['driver_pct']:>9.2f} {med['driver_thread_pct']:>8.2f} {med['caller_pct']:>8.2f} "
              f"{med['bare_pct']:>7.2f} {med['ratio_vs_bare']:>6.2f} {med['emulator_pct']:>10.2f} "
              f"{med['state_hz']:>9.1f} {med['command_hz']:>7.1f} {med['frame_errors']:>6.0f}")
    print("driver % = CPU of the driver's thread + the caller inside its methods, % of one core (medians)")
    return results
