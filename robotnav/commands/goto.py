"""``robotnav goto X Y [YAW] [--wait]``: send the service a goal in the map frame.

Refused with the reason when outside the map or in an obstacle (exit 2) or unreachable (exit 1).
With ``--wait`` it returns when the goal is reached (0), failed (1) or cancelled (3).
"""

from __future__ import annotations

import json

from robotnav.commands._client import ServiceRefused, add_common, connect, goal_text, request


def add_parser(sub):
    p = sub.add_parser("goto", help="send the running service a goal (map frame); --wait for the outcome")
    p.add_argument("x", type=float, help="m, map frame")
    p.add_argument("y", type=float, help="m, map frame")
    p.add_argument("yaw", type=float, nargs="?", help="rad (optional: any heading will do)")
    p.add_argument("--wait", action="store_true", help="return when the goal is reached (0), failed (1) or cancelled (3)")
    add_common(p)
    return p


def run(args) -> int:
    from robotnav.runtime.protocol import OUTCOME_EXIT

    with connect(args) as client:
        reply = request(client, {"cmd": "goto", "x": args.x, "y": args.y, "yaw": args.yaw})
        goal = reply["goal"]
        print(json.dumps(reply) if args.json else f"{goal_text(goal)} accepted")
        if not args.wait:
            return 0
        return wait_for(client, args, goal, OUTCOME_EXIT)


def wait_for(client, args, goal: dict, outcome_exit) -> int:
    try:
        done = request(client, {"cmd": "wait", "goal_id": goal["id"]}, timeout_s=None)["goal"]
    except KeyboardInterrupt:
        print(f"no longer waiting; {goal_text(goal)} goes on (robotnav cancel stops it)")
        return 130
    except ServiceRefused as e:
        raise ServiceRefused(f"waiting for goal {goal['id']}: {e}", 1) from None
    outcome = done.get("outcome") or "failed"
    if args.json:
        print(json.dumps({"ok": True, "goal": done}))
    else:
        reason = done.get("reason") or ""
        print(f"{goal_text(done)} {outcome}" + (f": {reason}" if reason else ""))
    return outcome_exit.get(outcome, 1)
