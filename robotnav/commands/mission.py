"""``robotnav mission FILE [--wait]``: send the service a mission file's waypoints (in order, or
in a loop with ``loop: true``). The file's ``map`` must be the map the service runs."""

from __future__ import annotations

import json

from robotnav.commands._client import add_common, connect, goal_text, request


def add_parser(sub):
    p = sub.add_parser("mission", help="send the running service a mission file's waypoints")
    p.add_argument("file", help="mission YAML (a path or a bundled mission's name, e.g. lab_patrol)")
    p.add_argument("--wait", action="store_true", help="return when the mission ends: reached (0), failed (1), cancelled (3)")
    add_common(p)
    return p


def run(args) -> int:
    from robotnav.commands.goto import wait_for
    from robotnav.core import resources
    from robotnav.runtime.mission_file import load_mission
    from robotnav.runtime.protocol import OUTCOME_EXIT

    path = resources.resolve("mission", args.file, "mission")
    mf = load_mission(path)
    req = {"cmd": "mission", "waypoints": [list(w) for w in mf.waypoints], "loop": mf.loop,
           "map": str(mf.map.resolve())}
    with connect(args) as client:
        reply = request(client, req)
        goal = reply["goal"]
        print(json.dumps(reply) if args.json else f"{goal_text(goal)} accepted" + (" (loop)" if mf.loop else ""))
        if not args.wait:
            return 0
        return wait_for(client, args, goal, OUTCOME_EXIT)
