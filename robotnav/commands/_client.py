"""What the client commands (goto, mission, cancel, pose, status, estop, resume) share: the
``--socket`` and ``--json`` options, one request, and a refusal turned into one line and the
exit status of its code (:data:`robotnav.runtime.protocol.EXIT_STATUS`).

No numpy or scipy here or in the client commands: they start in a fraction of a second.
"""

from __future__ import annotations

import json

from robotnav.core.errors import RobotnavError


class ServiceRefused(RobotnavError):
    """The service said no (or is not there): one line, the exit status of the reply's code."""

    def __init__(self, text: str, exit_status: int) -> None:
        super().__init__(text)
        self.exit_status = exit_status


def add_common(p) -> None:
    p.add_argument("--socket", metavar="PATH", help="the service's socket (default: the first that exists of robotnav serve's default, "
                   "/run/robotnav/robotnav.sock, $XDG_RUNTIME_DIR/robotnav.sock, /tmp/robotnav-$UID/robotnav.sock)")
    p.add_argument("--json", action="store_true", help="print the service's replies as JSON lines")


def connect(args):
    from robotnav.runtime.protocol import Client, Unavailable, client_socket_path

    path = args.socket or client_socket_path()
    try:
        return Client(path)
    except Unavailable as e:
        raise ServiceRefused(str(e), 1) from None


def request(client, req: dict, timeout_s: float | None = 10.0) -> dict:
    """Send one request; a refusal raises :class:`ServiceRefused`."""
    from robotnav.runtime.protocol import EXIT_STATUS, Unavailable

    try:
        reply = client.request(req, timeout_s=timeout_s)
    except Unavailable as e:
        raise ServiceRefused(str(e), 1) from None
    if not reply.get("ok"):
        code = str(reply.get("code", ""))
        raise ServiceRefused(f"{req.get('cmd')}: {reply.get('error', 'refused')}", EXIT_STATUS.get(code, 1))
    return reply


def call(args, req: dict) -> dict:
    """Connect, send one request, print the reply if ``--json``; the reply."""
    with connect(args) as client:
        reply = request(client, req)
    if args.json:
        print(json.dumps(reply))
    return reply


def simple(name: str, help_text: str):
    """add_parser / run for a command that is just ``{"cmd": name}`` (cancel, estop, resume)."""

    def add_parser(sub):
        p = sub.add_parser(name, help=help_text)
        add_common(p)
        return p

    def run(args) -> int:
        reply = call(args, {"cmd": name})
        if not args.json:
            print(_describe(name, reply))
        return 0

    return add_parser, run


def _describe(name: str, reply: dict) -> str:
    if name == "cancel":
        gid = reply.get("cancelled")
        return "nothing to cancel" if gid is None else f"goal {gid} cancelled"
    if name == "estop":
        return "e-stop latched: motors stopped; `robotnav resume` clears it"
    if name == "resume":
        return "e-stop cleared" if reply.get("was_latched") else "no e-stop was latched"
    return "ok"


def goal_text(goal: dict) -> str:
    pts = ", ".join(f"({w[0]:g}, {w[1]:g})" for w in goal.get("waypoints", []))
    return f"goal {goal.get('id')} {pts}"
