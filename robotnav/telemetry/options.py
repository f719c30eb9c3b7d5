"""Telemetry's options and their command-line form (light: no numpy, no Foxglove, so that
``robotnav --help`` stays fast)."""

from __future__ import annotations

import argparse
import dataclasses
import pathlib

from robotnav.core.errors import UsageError


@dataclasses.dataclass(frozen=True)
class TelemetryOptions:
    record: pathlib.Path | None = None
    record_dir: pathlib.Path | None = None
    record_max_mb: float = 1024.0
    live: tuple[str, int] | None = None
    blackbox_dir: pathlib.Path | None = None
    blackbox_s: float = 30.0
    blackbox_max_mb: float = 64.0
    blackbox_keep: int = 20
    blackbox_min_interval_s: float = 10.0
    queue_size: int = 512
    costmap_period_s: float = 1.0
    lossless: bool = False
    """Wait for room in the writer's socket instead of dropping (the simulator off real time:
    simulated time waits, and replay needs every cycle). Otherwise a snapshot that finds no room is
    dropped and counted: the control thread never waits for the writer process."""

    @property
    def active(self) -> bool:
        return bool(self.record or self.record_dir or self.live or self.blackbox_dir)


def add_arguments(p: argparse.ArgumentParser, *, blackbox_default: str) -> None:
    g = p.add_argument_group("recording and live view")
    g.add_argument("--record", metavar="FILE.mcap", help="record every channel to this MCAP file")
    g.add_argument("--record-dir", metavar="DIR", help="record to rotating MCAP files in DIR")
    g.add_argument("--record-max-mb", type=float, default=1024.0, metavar="N",
                   help="--record-dir: delete the oldest files beyond N MB (default: %(default)s)")
    g.add_argument("--live", metavar="[HOST:]PORT",
                   help="serve the Foxglove WebSocket protocol (bound to 127.0.0.1 unless HOST is given)")
    g.add_argument("--blackbox-dir", metavar="DIR",
                   help=f"where the black box (the last 30 s) is written on a safety stop, fault or crash "
                        f"(default: {blackbox_default})")
    g.add_argument("--no-blackbox", action="store_true", help="keep no black box")


def parse_live(spec: str | None) -> tuple[str, int] | None:
    if spec is None:
        return None
    host, _, port = spec.rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    try:
        n = int(port)
    except ValueError:
        n = -1
    if not 0 <= n <= 65535:
        raise UsageError(f"--live: expected [HOST:]PORT with PORT 0-65535, got {spec!r}")
    return host, n


def options_from_args(args: argparse.Namespace, *, blackbox_dir: pathlib.Path | None) -> TelemetryOptions:
    """``blackbox_dir``: the command's default (None: no black box unless ``--blackbox-dir``)."""
    from robotnav.core.outputs import check_output

    record = check_output(getattr(args, "record", None), "--record", (".mcap",))
    if record is not None and getattr(args, "record_dir", None):
        raise UsageError("--record and --record-dir: give one of them")
    if not args.record_max_mb > 0:
        raise UsageError(f"--record-max-mb: expected a size > 0 MB, got {args.record_max_mb:g}")
    bb = pathlib.Path(args.blackbox_dir) if args.blackbox_dir else blackbox_dir
    if args.no_blackbox:
        bb = None
    return TelemetryOptions(record=None if record is None else pathlib.Path(record),
                            record_dir=pathlib.Path(args.record_dir) if args.record_dir else None,
                            record_max_mb=float(args.record_max_mb), live=parse_live(args.live),
                            blackbox_dir=bb)
