"""The service's local protocol: JSON lines over a Unix stream socket (README, "The service").

A request is one JSON object on one line with a ``cmd``; the reply is one JSON object on one line,
``{"ok": true, ...}`` or ``{"ok": false, "code": CODE, "error": "one line"}``. A request may carry
an ``id`` (any JSON value), echoed in its reply. Shared by ``robotnav serve`` and the client
commands, so it imports nothing heavy (the clients must start in well under a second).
"""

from __future__ import annotations

import json
import os
import pathlib
import socket
from types import MappingProxyType
from typing import Any, Mapping

MAX_LINE_BYTES = 64 * 1024
SOCKET_NAME = "robotnav.sock"

COMMANDS = ("status", "goto", "wait", "cancel", "pose", "localise", "mission", "estop", "resume", "teleop",
            "teleop_end")

# error codes and the exit status a client command gives for each
EXIT_STATUS: Mapping[str, int] = MappingProxyType({
    "bad_request": 2,      # malformed JSON, a missing or wrong field, an unknown command
    "outside_map": 2,
    "occupied": 2,         # in an obstacle, or closer to one than the inflation radius
    "no_path": 1,          # no free connection from the robot to the goal
    "estop": 1,            # e-stop latched: goals refused until resume
    "pose_unknown": 1,     # the robot's pose has not been set: goals refused until it is
    "busy": 1,             # the control loop did not answer in time; or teleop holds the robot
    "unavailable": 1,      # no service on the socket
})

# how a goal ended, and the exit status of ``robotnav goto --wait`` for each
OUTCOME_EXIT: Mapping[str, int] = MappingProxyType({"reached": 0, "failed": 1, "cancelled": 3})


class ProtocolError(Exception):
    """A request or reply that is not a JSON object on one line."""


def default_socket_path(environ: Mapping[str, str] | None = None) -> pathlib.Path:
    """``$RUNTIME_DIRECTORY/robotnav.sock`` under systemd, else ``$XDG_RUNTIME_DIR/robotnav.sock``,
    else ``/tmp/robotnav-$UID/robotnav.sock``."""
    env = os.environ if environ is None else environ
    runtime = env.get("RUNTIME_DIRECTORY", "").split(":")[0]
    if runtime:
        return pathlib.Path(runtime) / SOCKET_NAME
    if env.get("XDG_RUNTIME_DIR"):
        return pathlib.Path(env["XDG_RUNTIME_DIR"]) / SOCKET_NAME
    return pathlib.Path(f"/tmp/robotnav-{os.getuid()}") / SOCKET_NAME


SYSTEM_SOCKET = pathlib.Path("/run/robotnav") / SOCKET_NAME  # the systemd unit's RuntimeDirectory


def client_socket_path(environ: Mapping[str, str] | None = None) -> pathlib.Path:
    """Where a client looks without ``--socket``: the first that exists of the service's default,
    the system service's ``/run/robotnav/robotnav.sock``, ``$XDG_RUNTIME_DIR`` and ``/tmp``."""
    env = os.environ if environ is None else environ
    candidates = [default_socket_path(env), SYSTEM_SOCKET,
                  default_socket_path({"XDG_RUNTIME_DIR": env.get("XDG_RUNTIME_DIR", "")}),
                  default_socket_path({})]
    for c in candidates:
        if c.exists():
            return c
    return candidates[0]


def encode(obj: Mapping[str, Any]) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode() + b"\n"


def decode(line: bytes) -> dict:
    try:
        obj = json.loads(line)
    except (ValueError, UnicodeDecodeError) as e:
        raise ProtocolError(f"not JSON: {e}") from None
    if not isinstance(obj, dict):
        raise ProtocolError(f"expected a JSON object, got {type(obj).__name__}")
    return obj


def error(code: str, text: str) -> dict:
    return {"ok": False, "code": code, "error": text.replace("\n", " ")}


class Unavailable(Exception):
    """No service answers on the socket (or it went away mid-request)."""


class Client:
    """One connection to the service; ``request`` sends a line and reads one line back."""

    def __init__(self, path: str | os.PathLike, timeout_s: float | None = 10.0) -> None:
        self.path = str(path)
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self._sock.settimeout(timeout_s)
        try:
            self._sock.connect(self.path)
        except (FileNotFoundError, ConnectionRefusedError) as e:
            self._sock.close()
            raise Unavailable(f"no service on {self.path} ({e.strerror}): is `robotnav serve` running?") from None
        except PermissionError:
            self._sock.close()
            raise Unavailable(f"{self.path}: permission denied (is this user in the service's group?)") from None
        self._file = self._sock.makefile("rb")

    def request(self, obj: Mapping[str, Any], timeout_s: float | None = 10.0) -> dict:
        self._sock.settimeout(timeout_s)
        try:
            self._sock.sendall(encode(obj))
            line = self._file.readline(MAX_LINE_BYTES + 1)
        except TimeoutError:
            raise Unavailable(f"no reply from {self.path} within {timeout_s:g} s") from None
        except OSError as e:
            raise Unavailable(f"{self.path}: {e}") from None
        if not line:
            raise Unavailable(f"{self.path}: the service closed the connection")
        try:
            return decode(line)
        except ProtocolError as e:
            raise Unavailable(f"{self.path}: bad reply: {e}") from None

    def close(self) -> None:
        self._file.close()
        self._sock.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
