"""``robotnav probe lidar|imu|motors``: talk to freshly wired hardware and report what answers.

Each device family provides ``drivers/<family>/probe.py`` with ``add_arguments(parser)`` and
``run(args) -> int``. A probe runs in a :class:`robotnav.runtime.lifecycle.Lifecycle`: any stop
signal closes the device it opened and exits 0. A device another process holds is refused: one line
naming the holder, exit 2.
That module (and the driver, numpy, scipy behind it) is imported only when
its family's arguments are parsed, so ``robotnav --help`` stays instant.
"""

from __future__ import annotations

import argparse
import importlib

FAMILIES = {
    "lidar": "Probe an RPLidar: model, firmware, hardware, serial and health, then N revolutions",
    "imu": "Probe an MPU-9250-family IMU: chip, magnetometer, achieved rate, mean and std of each axis",
    "motors": "Probe the motor MCU: version, status and a few wheel states",
}


class _LazyParser(argparse.ArgumentParser):
    """A subcommand parser whose arguments are added by ``configure(parser)`` just before it first
    parses (argparse hands a chosen subcommand's arguments to its parser's ``parse_known_args``)."""

    def __init__(self, *args, configure=None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._configure = configure

    def parse_known_args(self, args=None, namespace=None):
        if self._configure is not None:
            configure, self._configure = self._configure, None
            configure(self)
        return super().parse_known_args(args, namespace)


def _family(name: str):
    def configure(fp: argparse.ArgumentParser) -> None:
        module = importlib.import_module(f"drivers.{name}.probe")
        module.add_arguments(fp)
        fp.set_defaults(_probe=module.run)
    return configure


def add_parser(sub):
    p = sub.add_parser("probe", help="probe a device: lidar, imu or motors")
    fam = p.add_subparsers(dest="family", metavar="DEVICE", required=True, parser_class=_LazyParser)
    for name, help_ in FAMILIES.items():
        fp = fam.add_parser(name, help=help_, configure=_family(name))
        fp.add_argument("--log-level", default=argparse.SUPPRESS, choices=["debug", "info", "warning", "error"])
    return p


def run(args) -> int:
    from robotnav.runtime.lifecycle import Lifecycle

    # a stop signal unwinds the probe, so the device is closed (the lidar stopped) before exit 0
    with Lifecycle(f"robotnav probe {args.family}", hard_exit_after_s=1.5, exit_on_signal=True) as lc:
        return int(args._probe(args) or 0)
    return lc.exit_status
