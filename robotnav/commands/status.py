"""``robotnav status [--watch]``: what the service is doing: state, pose and its uncertainty, goal
and distance left, speed, drivers, safety stops by cause, cycle timing, uptime."""

from __future__ import annotations

import json
import math
import time

from robotnav.commands._client import add_common, connect, request


def add_parser(sub):
    p = sub.add_parser("status", help="the running service's state, pose, goal, drivers and timing")
    p.add_argument("--watch", action="store_true", help="repeat until Ctrl-C")
    p.add_argument("--interval", type=float, default=1.0, metavar="S", help="--watch period (default: %(default)s s)")
    add_common(p)
    return p


def run(args) -> int:
    with connect(args) as client:
        try:
            while True:
                st = request(client, {"cmd": "status"})["status"]
                print(json.dumps(st) if args.json else render(st), flush=True)
                if not args.watch:
                    return 0
                time.sleep(max(args.interval, 0.1))
                if not args.json:
                    print()
        except KeyboardInterrupt:  # the way out of --watch
            if not args.watch:
                raise
            return 0


def render(st: dict) -> str:
    p = st["pose"]
    cov = st.get("covariance_xy_yaw") or [[0, 0, 0], [0, 0, 0], [0, 0, 0]]
    pos_std = math.sqrt(max(cov[0][0] + cov[1][1], 0.0))
    yaw_std = math.sqrt(max(cov[2][2], 0.0))
    lines = [f"state:     {st['state']}" + ("  (E-STOP LATCHED)" if st.get("estop") else "")]
    if p.get("known"):
        loc = st.get("localization", {})
        lines.append(f"pose:      ({p['x']:.3f}, {p['y']:.3f}, {p['yaw']:.3f})  ±{pos_std * 100:.1f} cm, "
                     f"±{math.degrees(yaw_std):.1f}°" + ("" if loc.get("healthy") else f"  [{loc.get('reason')}]"))
    else:
        lines.append("pose:      unknown (robotnav pose X Y YAW)")
    g = st.get("goal")
    if g:
        wp = f" waypoint {g['waypoint']}/{g['waypoints']}" + (" (loop)" if g.get("loop") else "")
        lines.append(f"goal:      {g['id']} ({g['x']:g}, {g['y']:g}){wp}, {g['distance_m']:.2f} m left")
    else:
        lines.append("goal:      none")
    last = st.get("last_goal")
    if last:
        lines.append(f"last goal: {last['id']} {last['outcome']}" + (f": {last['reason']}" if last.get("reason") else ""))
    s = st["speed"]
    lines.append(f"speed:     vx {s['vx_mps']:.2f} m/s, vy {s['vy_mps']:.2f} m/s, wz {s['wz_radps']:.2f} rad/s")
    for name, d in st["drivers"].items():
        lines.append(f"{name + ':':<10} {d['status']}")
    sf = st["safety"]
    stops = ", ".join(f"{k} {v}" for k, v in sf["stops"].items()) or "none"
    lines.append(f"safety:    {sf['cause'] or 'clear'}; stops: {stops}")
    lp = st["loop"]
    lines.append(f"loop:      {lp['rate_hz']:g} Hz, {lp['cycles']} cycles, p50 {lp['cycle_ms_p50']:.2f} ms, "
                 f"p99 {lp['cycle_ms_p99']:.2f} ms, {lp['overruns']} overruns")
    lines.append(f"uptime:    {st['uptime_s']:.0f} s")
    return "\n".join(lines)
