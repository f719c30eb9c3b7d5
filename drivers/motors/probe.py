"""Probe the motor MCU: version, status and a few wheel states (run this first after wiring).

``robotnav probe motors --port /dev/ttyACM0`` or ``--can can0 [--interface socketcan|virtual|slcan]``.
It never commands motion: it connects, does the version handshake, and listens.
"""

from __future__ import annotations

import time

import numpy as np

from drivers.base import DriverDeps
from firmware_proto.catalog import MAX_NODE_ID
from robotnav.core.clock import MonotonicClock
from robotnav.core.errors import UsageError


def add_arguments(p) -> None:
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--port", help="serial port of the MCU, e.g. /dev/ttyACM0")
    where.add_argument("--can", metavar="CHANNEL", help="CAN channel of the MCU, e.g. can0")
    p.add_argument("--interface", default="socketcan", choices=["socketcan", "virtual", "slcan"],
                   help="python-can interface for --can (default socketcan)")
    p.add_argument("--baud", type=int, default=115200, help="serial baud rate (default 115200)")
    p.add_argument("--node", type=int, default=0, metavar="0..15", help="CAN node id (default 0)")
    p.add_argument("--states", type=int, default=5, help="wheel states to print (default 5)")
    p.add_argument("--counts-per-rev", type=int, default=1320, help="encoder counts per wheel revolution")
    p.add_argument("--timeout", type=float, default=2.0,
                   help="wait this long for each handshake, s (default 2; sized for a loaded Pi)")
    p.add_argument("--attempts", type=int, default=3, help="handshakes to try before giving up (default 3)")


def _check(args) -> None:
    """Bad arguments are one line and exit status 2, like every other input."""
    if args.baud <= 0:
        raise UsageError(f"--baud: expected a whole number > 0, got {args.baud}")
    if not 0 <= args.node <= MAX_NODE_ID:
        raise UsageError(f"--node: expected a CAN node id from 0 to {MAX_NODE_ID}, got {args.node}")
    if args.states < 1:
        raise UsageError(f"--states: expected a whole number >= 1, got {args.states}")
    if args.counts_per_rev < 1:
        raise UsageError(f"--counts-per-rev: expected a whole number >= 1, got {args.counts_per_rev}")
    if not args.timeout > 0:
        raise UsageError(f"--timeout: expected a number of seconds > 0, got {args.timeout}")
    if not 1 <= args.attempts <= 20:
        raise UsageError(f"--attempts: expected a whole number from 1 to 20, got {args.attempts}")


def _driver(args):
    deps = DriverDeps(MonotonicClock(), counts_per_rev=args.counts_per_rev)
    common = {"handshake_timeout_s": args.timeout, "open_attempts": args.attempts}
    if args.port:
        from drivers.motors.mcu_serial import McuSerial

        return McuSerial(McuSerial.Params(port=args.port, baud=args.baud, **common), deps)
    from drivers.motors.mcu_can import McuCan

    return McuCan(McuCan.Params(interface=args.interface, channel=args.can, node_id=args.node, **common), deps)


def run(args) -> int:
    _check(args)
    d = _driver(args)
    with d:  # DeviceError / DeviceBusy / ProtocolVersionMismatch: one line from the CLI
        v = d.version()
        tries = f"attempt {d.open_attempts_used} of {args.attempts}"
        print(f"motor controller on {d.link.transport.name} (answered in {d.open_wait_s:.2f} s, {tries})")
        print(f"  protocol {v.protocol}, firmware {v.firmware}, hardware rev {v.hw_rev}, node {v.node_id}")
        # a status sent after the handshake's STOP (one status period later) is the current one
        t_open = time.monotonic()
        deadline = t_open + 1.0
        while time.monotonic() < deadline and (d.status() is None or d.status().stamp < t_open + 0.15):
            time.sleep(0.01)
        st = d.status()
        if st is None:
            print("  status: none received within 1 s")
        else:
            faults = ", ".join(sorted(st.faults)) or "none"
            print(f"  status: mode {st.mode}, faults {faults}, battery {st.battery_v:.2f} V, "
                  f"last command seq {st.last_cmd_seq}, MCU rx errors {st.rx_errors}")
        seen, last, t0 = 0, None, None
        deadline = time.monotonic() + 2.0
        while seen < args.states and time.monotonic() < deadline:
            s = d.latest_state()
            if s is not None and s is not last:
                last, seen = s, seen + 1
                t0 = s.stamp if t0 is None else t0
                with np.printoptions(precision=3, suppress=True):
                    print(f"  wheel state t=+{s.stamp - t0:.3f} s counts {s.encoder_counts} "
                          f"speeds {s.wheel_speeds_radps} rad/s")
            time.sleep(0.005)
        h = d.health()
        counters = ", ".join(f"{k} {v}" for k, v in sorted(h.counters.items()))
        print(f"  link: {h.status}; {counters}")
    return 0 if seen >= args.states else 1
