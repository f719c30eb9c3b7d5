"""``robotnav probe lidar|imu|motors``: talk to freshly wired hardware and report what answers.

Each device family provides ``drivers/<family>/probe.py`` with ``add_arguments(parser)`` and
``run(args) -> int``. A probe runs in a :class:`robotnav.runtime.lifecycle.Lifecycle`: any stop
signal closes the device it opened and exits 0. A device another process holds is refused: one line
naming the holder, exit 2.
"""

from __future__ import annotations

import argparse
import importlib

FAMILIES = ("lidar", "imu", "motors")


def add_parser(sub):
    p = sub.add_parser("probe", help="probe a device: lidar, imu or motors")
    fam = p.add_subparsers(dest="family", metavar="DEVICE", required=True)
    for name in FAMILIES:
        try:
            module = importlib.import_module(f"drivers.{name}.probe")
        except ModuleNotFoundError as e:
            if e.name in (f"drivers.{name}.probe", f"drivers.{name}"):
                continue
            raise
        fp = fam.add_parser(name, help=(module.__doc__ or "").strip().split("\n")[0])
        fp.add_argument("--log-level", default=argparse.SUPPRESS, choices=["debug", "info", "warning", "error"])
        module.add_arguments(fp)
        fp.set_defaults(_probe=module.run)
    return p


def run(args) -> int:
    from robotnav.runtime.lifecycle import Lifecycle

    # a stop signal unwinds the probe, so the device is closed (the lidar stopped) before exit 0
    with Lifecycle(f"robotnav probe {args.family}", hard_exit_after_s=1.5, exit_on_signal=True) as lc:
        return int(args._probe(args) or 0)
    return lc.exit_status
