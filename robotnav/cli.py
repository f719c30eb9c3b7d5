"""The ``robotnav`` command. Each subcommand lives in ``robotnav/commands/<name>.py`` and provides
``add_parser(subparsers)`` and ``run(args) -> int``; heavy imports happen inside ``run``.

Every typed failure becomes one line on stderr and its exit status (2 for bad input); there is no
traceback unless ``--log-level debug``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from robotnav import __version__
from robotnav.core.errors import RobotnavError
from robotnav.runtime import numba_cache

COMMANDS = ("check_config", "plan", "sim", "run", "map", "serve", "goto", "mission", "cancel", "pose",
            "status", "estop", "resume", "install_service", "bench", "probe", "warmup", "teleop",
            "replay", "report", "calibrate")

log = logging.getLogger("robotnav")


LOG_LEVELS = ["debug", "info", "warning", "error"]


def _add_common(p: argparse.ArgumentParser, top: bool = False) -> None:
    # given before or after the subcommand; a subcommand's absent option keeps the top-level value
    p.add_argument("--log-level", choices=LOG_LEVELS, default="info" if top else argparse.SUPPRESS,
                   help="logging verbosity (default: info)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="robotnav", description="robotnav: improved A* + DWA navigation for a mecanum robot")
    parser.add_argument("--version", action="version", version=f"robotnav {__version__}")
    _add_common(parser, top=True)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"robotnav.commands.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"robotnav.commands.{name}":
                continue  # command not built yet
            raise
        p = module.add_parser(sub)
        _add_common(p)
        p.set_defaults(_run=module.run)
    return parser


def setup_logging(level: str) -> None:
    logging.basicConfig(level=getattr(logging, level.upper()), stream=sys.stderr,
                        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s", datefmt="%H:%M:%S",
                        force=True)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    setup_logging(args.log_level)
    numba_cache.setup()  # before any command imports numba: a home-less service user must not crash
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    try:
        return int(args._run(args) or 0)
    except RobotnavError as e:
        if args.log_level == "debug":
            log.exception("failed")
        print(f"robotnav: {e}", file=sys.stderr)
        return e.exit_status
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # output piped into head & co.: stop quietly
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
