"""Probe an MPU-9250-family IMU: chip, magnetometer, achieved rate, mean and std of each axis.

``robotnav probe imu [--bus 1] [--address 0x68] [--seconds S] [--rate-hz R] [--json OUT]``

``--fake CHIP`` is for testing without hardware: the probe then talks to the fake SMBus of
:mod:`drivers.imu.fake_smbus` holding that chip (at rest, with a little noise) instead of
``/dev/i2c-N``. Everything else (the driver, its setup and sampling thread) is the real code.
"""

from __future__ import annotations

import json
import threading

import numpy as np

from drivers.base import DriverDeps
from drivers.imu.mpu9250 import Mpu9250
from robotnav.core.clock import MonotonicClock
from robotnav.core.errors import UsageError
from robotnav.core.outputs import check_output, write_output

FAKE_CHIPS = {"mpu9250": 0x71, "mpu9255": 0x73, "mpu6500": 0x70}
AXES = ("x", "y", "z")


def add_arguments(p) -> None:
    p.add_argument("--bus", type=int, default=1, help="I2C bus number (default 1: /dev/i2c-1)")
    p.add_argument("--address", type=lambda s: int(s, 0), default=0x68, help="0x68 (default) or 0x69")
    p.add_argument("--seconds", type=float, default=2.0, help="how long to sample (default 2)")
    p.add_argument("--rate-hz", type=float, default=100.0, help="sampling rate (default 100)")
    p.add_argument("--json", metavar="OUT", help="write the figures as JSON")
    p.add_argument("--fake", choices=sorted(FAKE_CHIPS), metavar="CHIP",
                   help="testing only: use the built-in fake SMBus with this chip "
                        f"({', '.join(sorted(FAKE_CHIPS))}) instead of the I2C bus")


def _stats(rows: list[np.ndarray]) -> dict:
    a = np.asarray(rows)
    return {ax: {"mean": float(a[:, i].mean()), "std": float(a[:, i].std())} for i, ax in enumerate(AXES)}


def run(args) -> int:
    if not args.seconds > 0:
        raise UsageError(f"--seconds: expected a number > 0, got {args.seconds}")
    if args.address not in (0x68, 0x69):
        raise UsageError(f"--address: expected 0x68 or 0x69, got 0x{args.address:02X}")
    if not 1 <= args.rate_hz <= 200:
        raise UsageError(f"--rate-hz: expected a number from 1 to 200, got {args.rate_hz}")
    json_out = check_output(args.json, "--json")
    clock = MonotonicClock()
    bus = None
    if args.fake:
        from drivers.imu.fake_smbus import FakeMpu9250

        bus = FakeMpu9250(who_am_i=FAKE_CHIPS[args.fake], address=args.address, clock=clock,
                          noise_std=(0.02, 0.002, 0.3e-6), seed=1)
    params = Mpu9250.Params(bus=args.bus, address=args.address, rate_hz=args.rate_hz)
    imu = Mpu9250(params, DriverDeps(clock, smbus=bus))
    accel, gyro, mag = [], [], []
    with imu:
        info = imu.identity()
        where = "fake SMBus" if args.fake else f"bus {args.bus}"
        print(f"chip:         {imu.chip} (WHO_AM_I 0x{imu.who_am_i:02X}) on {where} address 0x{args.address:02X}")
        print(f"magnetometer: {'AK8963 found' if imu.has_magnetometer else 'not found'}", flush=True)
        t0 = clock.now()
        done = threading.Event()
        while not done.wait(0.05) and clock.now() - t0 < args.seconds:
            for s in imu.read_samples():
                accel.append(s.accel)
                gyro.append(s.gyro)
                if s.mag is not None:
                    mag.append(s.mag)
        for s in imu.read_samples():
            accel.append(s.accel)
            gyro.append(s.gyro)
            if s.mag is not None:
                mag.append(s.mag)
        elapsed = clock.now() - t0
        health = imu.health()
        counters = imu.counters()
    rate = len(accel) / elapsed if elapsed > 0 else 0.0
    report = {"chip": imu.chip, "who_am_i": imu.who_am_i, "model": info.model,
              "magnetometer": imu.has_magnetometer, "samples": len(accel), "seconds": round(elapsed, 3),
              "rate_hz": round(rate, 2), "target_rate_hz": args.rate_hz,
              "chip_output_rate_hz": imu.device_rate_hz, "health": health.status, "counters": counters}
    print(f"rate:         {rate:.1f} Hz achieved (target {args.rate_hz:g} Hz; chip output "
          f"{imu.device_rate_hz:g} Hz), {len(accel)} samples in {elapsed:.2f} s")
    for name, rows, unit in (("accel", accel, "m/s^2"), ("gyro", gyro, "rad/s"), ("mag", mag, "T")):
        if not rows:
            print(f"{name:5s}: no samples")
            continue
        st = _stats(rows)
        report[name] = st
        cells = "  ".join(f"{ax} {st[ax]['mean']:+.4g} ± {st[ax]['std']:.2g}" for ax in AXES)
        print(f"{name:5s} ({unit}, mean ± std, {len(rows)} samples): {cells}")
    print(f"health:       {health.status}; counters {counters}")
    if json_out is not None:
        print(f"wrote {write_output(json_out, json.dumps(report, indent=2), '--json')}")
    return 0 if accel else 1
