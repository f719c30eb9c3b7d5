"""Teleop of a running service (``robotnav teleop --socket PATH``): the keys' twist is sent over the
service's socket several times a second (``teleop`` requests); the service pauses navigation, runs
the twist through its own safety layer and answers with what it did. Leaving (Ctrl-C, end of
input, an error) sends ``teleop_end``; if that never arrives, the service's lease stops the robot
after its deadman and ends the session after a second of silence."""

from __future__ import annotations

import os
import time
import uuid
from typing import Any

from robotnav.core.types import Pose2D, Twist2D
from robotnav.teleop.deadman import TeleopSession
from robotnav.teleop.obstacle import Nearest
from robotnav.teleop.screen import Screen, View
from robotnav.teleop.terminal import KeyReader

SEND_PERIOD_S = 0.1


def new_session_id() -> str:
    return f"{os.getpid()}-{uuid.uuid4().hex[:8]}"


def teleop_request(session_id: str, twist: Twist2D) -> dict:
    return {"cmd": "teleop", "session": session_id, "vx": twist.vx, "vy": twist.vy, "wz": twist.wz}


def view_from_reply(reply: dict, session: TeleopSession, asked: Twist2D, note: str = "") -> View:
    t: dict[str, Any] = reply.get("teleop", {})
    sent = t.get("sent") or {}
    pose = t.get("pose")
    near = t.get("nearest")
    km = session.keymap
    return View(asked=asked, sent=Twist2D(sent.get("vx", 0.0), sent.get("vy", 0.0), sent.get("wz", 0.0)),
                safety_cause=t.get("safety_cause", ""), linear_mps=km.linear_mps, angular_radps=km.angular_radps,
                deadman_s=session.deadman.timeout_s, deadman_expired=session.deadman_expired,
                last_key=km.last_key, pose=None if pose is None else Pose2D(pose["x"], pose["y"], pose["yaw"]),
                localisation=t.get("localisation", ""),
                nearest=None if near is None else Nearest(near["distance_m"], near["bearing_rad"]),
                note=note)


def run_remote(request, session: TeleopSession, keys: KeyReader, screen: Screen, stop,
               period_s: float = SEND_PERIOD_S, session_id: str | None = None, note: str = "") -> str:
    """Send the session's twist every ``period_s`` until a quit key, end of input or ``stop``;
    ``request(obj) -> reply`` raises on a refusal. Returns why it ended."""
    sid = session_id or new_session_id()
    next_send = time.monotonic()  # pacing only: the deadman runs on the session's clock
    try:
        while True:
            if stop.is_set():
                return "stopped"
            session.on_keys(keys.read(max(0.0, min(next_send - time.monotonic(), 0.05))))
            if session.quit:
                return "quit key"
            if keys.closed:
                return "end of input"
            if time.monotonic() >= next_send:
                next_send += period_s
                if next_send < time.monotonic():
                    next_send = time.monotonic() + period_s
                asked = session.command()
                screen.draw(view_from_reply(request(teleop_request(sid, asked)), session, asked, note))
    finally:
        try:
            request({"cmd": "teleop_end", "session": sid})
        except Exception:  # the service is gone: its lease stops the robot by itself
            pass
