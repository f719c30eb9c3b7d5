"""Probe an RPLidar: model, firmware, hardware, serial and health, then N revolutions.

``robotnav probe lidar --port PORT [--baud B] [--scans N] [--mode standard|express] [--json OUT]``
prints how long the device took to answer, then, per revolution, the points and the rate in Hz, and at the end ``errors_recovered``: the
resynchronisations, restarts and reconnects the driver needed meanwhile. A port that another
process holds (a running robotnav, a second probe) is refused: one line naming the holder, exit 2.
"""

from __future__ import annotations

import json

import numpy as np

from drivers.base import DriverDeps
from drivers.lidar.rplidar_backend import RPLidarBackend
from robotnav.core.clock import MonotonicClock
from robotnav.core.errors import DeviceError, UsageError
from robotnav.core.outputs import check_output, write_output


def add_arguments(p) -> None:
    p.add_argument("--port", required=True, help="serial port, e.g. /dev/ttyUSB0")
    p.add_argument("--baud", type=int, default=115200, help="baud rate (default 115200)")
    p.add_argument("--scans", type=int, default=10, help="revolutions to read (default 10)")
    p.add_argument("--mode", choices=["standard", "express"], default="standard",
                   help="SCAN (standard) or EXPRESS_SCAN (default standard)")
    p.add_argument("--timeout-s", type=float, default=5.0, help="longest wait for one revolution")
    p.add_argument("--json", metavar="OUT", help="write the figures as JSON")


def run(args) -> int:
    if args.scans < 1:
        raise UsageError(f"--scans: expected a whole number >= 1, got {args.scans}")
    if args.baud <= 0:
        raise UsageError(f"--baud: expected a whole number > 0, got {args.baud}")
    if not args.timeout_s > 0:
        raise UsageError(f"--timeout-s: expected a number > 0, got {args.timeout_s}")
    json_out = check_output(args.json, "--json")
    params = RPLidarBackend.Params(port=args.port, baudrate=args.baud, scan_mode=args.mode)
    backend = RPLidarBackend(params, DriverDeps(MonotonicClock()))
    report: dict = {"port": args.port, "mode": args.mode}
    with backend:
        info = backend.info()
        health = backend.device_health()
        if health is None:  # open() reads it; a device that gave none did not open
            raise DeviceError(f"lidar on {args.port}: no health report")
        status, code = health
        report.update(model=info.model, firmware=info.firmware, hardware=info.hardware,
                      serial=info.serial, health={"status": status, "error_code": code})
        print(f"model:    {info.model}")
        print(f"firmware: {info.firmware}")
        print(f"hardware: {info.hardware}")
        print(f"serial:   {info.serial}")
        print(f"health:   {status} (error code 0x{code:04X})")
        print(f"answered: in {backend.open_wait_s:.2f} s", flush=True)
        report["open_wait_s"] = round(backend.open_wait_s or 0.0, 3)
        scans = []
        first_stamp: float | None = None
        for i in range(args.scans):
            scan = backend.next_scan(args.timeout_s)
            if scan is None:
                raise DeviceError(f"lidar on {args.port}: no revolution within {args.timeout_s:g} s "
                                  f"({i} of {args.scans} read; counters {backend.counters()})")
            n = len(scan)
            first_stamp = scan.stamp if first_stamp is None else first_stamp
            last_stamp = scan.stamp
            # the revolution's own period: time_offsets run over it in n equal steps
            period = float(scan.time_offsets[-1]) * n / max(n - 1, 1)
            hz = 1.0 / period if period > 0 else float("nan")
            valid = int(np.count_nonzero(scan.valid_mask()))
            scans.append({"points": n, "valid": valid, "hz": round(hz, 3)})
            print(f"scan {i + 1}: {n} points ({valid} valid), {hz:.2f} Hz", flush=True)
        recovered = backend.errors_recovered()
        counters = backend.counters()
    rates = [s["hz"] for s in scans if np.isfinite(s["hz"])]
    span = last_stamp - first_stamp if first_stamp is not None else 0.0  # --scans >= 1: set
    delivered = (len(scans) - 1) / span if span > 0 else float("nan")
    report.update(scans=scans, mean_hz=round(float(np.mean(rates)), 3) if rates else None,
                  delivered_hz=round(delivered, 3) if np.isfinite(delivered) else None,
                  errors_recovered=recovered, counters=counters)
    print(f"rate: {report['mean_hz']} Hz (rotation), {report['delivered_hz']} revolutions/s delivered")
    print(f"errors_recovered: {recovered}  (counters: {counters})")
    if json_out is not None:
        print(f"wrote {write_output(json_out, json.dumps(report, indent=2), '--json')}")
    return 0
