"""Probe the motor MCU: version, status and a few wheel states (run this first after wiring).

``robotnav probe motors --port /dev/ttyACM0`` or ``--can can0 [--interface socketcan|virtual|slcan]``.
Without ``--spin`` it never commands motion: it connects, does the version handshake, and
listens. With ``--spin`` (wheels off the ground!) it then spins each wheel in turn slowly and says
which encoder moved, which way and how fast, naming a swapped or reversed motor (exit 1 if any).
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
    p.add_argument("--spin", action="store_true",
                   help="wheel test (wheels off the ground!): spin each wheel in turn, report which moved, which way, how fast")
    p.add_argument("--spin-speed", type=float, default=3.0, metavar="RADPS",
                   help="wheel speed of the test, rad/s (default 3, about half a turn a second)")
    p.add_argument("--spin-time", type=float, default=1.0, metavar="S", help="how long each wheel spins, s (default 1)")
    p.add_argument("--json", metavar="FILE", help="with --spin: write the results as JSON")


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
    if not 0.2 <= args.spin_speed <= 10.0:
        raise UsageError(f"--spin-speed: expected a number of rad/s from 0.2 to 10 (slow: wheels off the ground), got {args.spin_speed}")
    if not 0.2 <= args.spin_time <= 10.0:
        raise UsageError(f"--spin-time: expected a number of seconds from 0.2 to 10, got {args.spin_time}")


def _driver(args):
    deps = DriverDeps(MonotonicClock(), counts_per_rev=args.counts_per_rev)
    common = {"handshake_timeout_s": args.timeout, "open_attempts": args.attempts}
    if args.spin:  # a pause in the wheel states on a busy Pi is not a lost link (the MCU's watchdog still stops)
        common["link_timeout_s"] = 0.5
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
        spun_ok = _spin(d, args) if args.spin and seen >= args.states else True
        h = d.health()
        counters = ", ".join(f"{k} {v}" for k, v in sorted(h.counters.items()))
        print(f"  link: {h.status}; {counters}")
    return 0 if seen >= args.states and spun_ok else 1


def _spin(d, args) -> bool:
    """The wheel test; True when every wheel is wired right."""
    import json

    from drivers.motors.spin import spin_wheels, summary

    print(f"wheel test (wheels off the ground): each wheel in turn at {args.spin_speed:+.2f} rad/s "
          f"for {args.spin_time:g} s", flush=True)
    results = spin_wheels(d, MonotonicClock(), counts_per_rev=args.counts_per_rev, speed_radps=args.spin_speed,
                          spin_s=args.spin_time)
    for r in results:
        print(f"  {r.line()}")
    faults = summary(results)
    print("  wiring: " + ("every wheel turns the right way on its own port" if not faults else "; ".join(faults)))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"wheels": [r.as_dict() for r in results], "faults": faults}, f, indent=2)
    return not faults
