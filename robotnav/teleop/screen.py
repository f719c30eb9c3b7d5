"""The teleop's screen: a few lines redrawn in place (ANSI: cursor up, erase line).

    robotnav teleop  <help>
    command  vx +0.20  vy +0.00 m/s  wz +0.00 rad/s  (key i)
    sent     vx +0.20  vy +0.00 m/s  wz +0.00 rad/s  safety: ok
    speeds   linear 0.20 m/s  angular 0.80 rad/s  deadman 0.5 s: live
    pose     x +1.000  y +1.000  yaw +0.000 rad  (localisation ok)  nearest obstacle 0.54 m at +12 deg
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
from typing import TextIO

from robotnav.core.types import Pose2D, Twist2D
from robotnav.teleop.keys import HELP
from robotnav.teleop.obstacle import Nearest


@dataclasses.dataclass(frozen=True)
class View:
    """Everything the screen shows, from either runner (local stack or service)."""

    asked: Twist2D
    sent: Twist2D
    safety_cause: str
    linear_mps: float
    angular_radps: float
    deadman_s: float
    deadman_expired: bool
    last_key: str
    pose: Pose2D | None
    localisation: str
    nearest: Nearest | None
    note: str = ""


def _twist(t: Twist2D) -> str:
    return f"vx {t.vx:+.2f}  vy {t.vy:+.2f} m/s  wz {t.wz:+.2f} rad/s"


def lines(v: View) -> list[str]:
    key = {" ": "space"}.get(v.last_key, v.last_key)
    pose = ("pose     unknown" if v.pose is None else
            f"pose     x {v.pose.x:+.3f}  y {v.pose.y:+.3f}  yaw {v.pose.yaw:+.3f} rad")
    near = ("nearest obstacle none seen" if v.nearest is None else
            f"nearest obstacle {v.nearest.distance_m:.2f} m at {math.degrees(v.nearest.bearing_rad):+.0f} deg")
    return [
        f"robotnav teleop  {HELP}",
        f"command  {_twist(v.asked)}  (key {key or '-'})",
        f"sent     {_twist(v.sent)}  safety: {v.safety_cause or 'ok'}",
        f"speeds   linear {v.linear_mps:.2f} m/s  angular {v.angular_radps:.2f} rad/s  "
        f"deadman {v.deadman_s:g} s: {'stopped' if v.deadman_expired else 'live'}",
        f"{pose}  ({v.localisation})  {near}",
        f"note     {v.note}" if v.note else "note     -",
    ]


class Screen:
    """Redraws its lines in place on a terminal (plain lines, one block per draw, elsewhere)."""

    def __init__(self, out: TextIO, ansi: bool = True) -> None:
        self.out = out
        self.ansi = ansi
        self._drawn = 0
        self._lock = threading.Lock()  # log lines come from driver threads too

    def draw(self, view: View) -> None:
        with self._lock:
            self._draw(view)

    def _draw(self, view: View) -> None:
        rows = lines(view)
        if self.ansi:
            up = f"\x1b[{self._drawn}F" if self._drawn else ""
            text = up + "".join(f"\x1b[2K{r}\n" for r in rows)  # the tty adds the \r
        else:
            text = "".join(f"{r}\n" for r in rows)
        self._drawn = len(rows)
        try:
            self.out.write(text)
            self.out.flush()
        except (OSError, ValueError):  # the terminal went away: nothing to show it on
            pass

    def message(self, text: str) -> None:
        """A line in place of the screen (the next draw starts afresh under it)."""
        with self._lock:
            up = f"\x1b[{self._drawn}F\x1b[J" if self.ansi and self._drawn else ""
            try:
                self.out.write(up + text.rstrip("\n") + "\n")
                self.out.flush()
            except (OSError, ValueError):
                pass
            self._drawn = 0


class ScreenLog(logging.Handler):
    """Log records as lines above the screen, so they neither scroll it away nor get overdrawn."""

    def __init__(self, screen: Screen, formatter: logging.Formatter | None = None) -> None:
        super().__init__()
        self.screen = screen
        if formatter is not None:
            self.setFormatter(formatter)

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.screen.message(self.format(record))
        except Exception:
            self.handleError(record)
