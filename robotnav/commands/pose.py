"""``robotnav pose X Y YAW``: tell the service where the robot is (resets localisation there).
``robotnav pose --global``: let the service find the pose on its map (the robot turns in place).
"""

from __future__ import annotations

import math
import time

from robotnav.commands._client import add_common, call

POLL_S = 0.5


def add_parser(sub):
    p = sub.add_parser("pose", help="set the robot's pose estimate in the running service (map frame), "
                                    "or find it on the map (--global)")
    p.add_argument("x", type=float, nargs="?", help="m")
    p.add_argument("y", type=float, nargs="?", help="m")
    p.add_argument("yaw", type=float, nargs="?", help="rad")
    p.add_argument("--global", dest="global_", action="store_true",
                   help="global localisation: the robot turns in place until it has found itself on the map "
                        "(exit 0 converged, 1 ambiguous or failed)")
    p.add_argument("--no-wait", action="store_true", help="with --global: start the search and return")
    add_common(p)
    return p


def run(args) -> int:
    from robotnav.core.errors import UsageError

    given = [v for v in (args.x, args.y, args.yaw) if v is not None]
    if args.global_:
        if given:
            raise UsageError("pose: give X Y YAW or --global, not both")
        return _global(args)
    if len(given) != 3 or not all(math.isfinite(v) for v in given):
        raise UsageError("pose: expected X Y YAW (finite numbers, m m rad) or --global")
    reply = call(args, {"cmd": "pose", "x": args.x, "y": args.y, "yaw": args.yaw})
    if not args.json:
        p = reply["pose"]
        print(f"pose set to ({p['x']:g}, {p['y']:g}, {p['yaw']:g})")
    return 0


def _global(args) -> int:
    from robotnav.commands._client import connect, request

    with connect(args) as client:
        request(client, {"cmd": "localise"})
        if args.no_wait:
            if not args.json:
                print("global localisation started")
            return 0
        while True:  # the service bounds the search (localization.global_localization.time_limit_s)
            time.sleep(POLL_S)
            st = request(client, {"cmd": "status"})["status"]
            g = st["localization"]["global"]
            if not g["active"]:
                break
    result = g["status"]
    if args.json:
        import json

        print(json.dumps({"result": result, "pose": st["pose"]}))
    else:
        print(f"global localisation {result}")
    return 0 if result.startswith("converged") else 1
