"""The service's side of teleop: who drives, what they asked for, and when they last said so.

A teleop client sends its command several times a second. The service holds it for at most
``deadman_s`` (then zero velocity: the client's keys stopped, or its messages did) and ends the
session after ``release_after_s`` of silence (the connection is gone): the robot stops and
navigation may take goals again.
"""

from __future__ import annotations

import dataclasses

from robotnav.core.types import ZERO_TWIST, Twist2D
from robotnav.teleop.deadman import DEADMAN_S

RELEASE_AFTER_S = 1.0


@dataclasses.dataclass
class TeleopLease:
    session: str
    started_t: float
    twist: Twist2D = ZERO_TWIST
    last_t: float = 0.0
    deadman_s: float = DEADMAN_S
    release_after_s: float = RELEASE_AFTER_S
    messages: int = 0

    def update(self, twist: Twist2D, now: float) -> None:
        self.twist, self.last_t = twist, now
        self.messages += 1

    def silent_s(self, now: float) -> float:
        return now - self.last_t

    def lost(self, now: float) -> bool:
        return self.silent_s(now) > self.release_after_s

    def command(self, now: float) -> Twist2D:
        """The twist to drive with now: the last one asked for, or zero once it is too old."""
        return ZERO_TWIST if self.silent_s(now) > self.deadman_s else self.twist

    def as_dict(self, now: float) -> dict:
        return {"session": self.session, "since_s": now - self.started_t, "silent_s": self.silent_s(now),
                "deadman": self.silent_s(now) > self.deadman_s, "messages": self.messages}
