"""``robotnav pose X Y YAW``: tell the service where the robot is (resets localisation there)."""

from __future__ import annotations

from robotnav.commands._client import add_common, call


def add_parser(sub):
    p = sub.add_parser("pose", help="set the robot's pose estimate in the running service (map frame)")
    p.add_argument("x", type=float, help="m")
    p.add_argument("y", type=float, help="m")
    p.add_argument("yaw", type=float, help="rad")
    add_common(p)
    return p


def run(args) -> int:
    reply = call(args, {"cmd": "pose", "x": args.x, "y": args.y, "yaw": args.yaw})
    if not args.json:
        p = reply["pose"]
        print(f"pose set to ({p['x']:g}, {p['y']:g}, {p['yaw']:g})")
    return 0
