"""Teleop with the stack in this process: the configured drivers (real or simulated, on the same
clock and loop as ``robotnav run``), localisation and perception for the screen, and the keys'
twist through the stack's safety layer (limits, acceleration, stop zone on the raw scan, stale
data) instead of the navigator's."""

from __future__ import annotations

import math

from robotnav.core.types import ZERO_TWIST
from robotnav.teleop.deadman import TeleopSession
from robotnav.teleop.gamepad import Gamepad
from robotnav.teleop.obstacle import nearest_obstacle
from robotnav.teleop.screen import Screen, View
from robotnav.teleop.terminal import KeyReader

REDRAW_PERIOD_S = 0.1


class TeleopBody:
    """The control loop's body: keys → session → ``stack.manual_twist`` → the stack's cycle."""

    def __init__(self, stack, session: TeleopSession, keys: KeyReader, screen: Screen,
                 redraw_period_s: float = REDRAW_PERIOD_S, gamepad: Gamepad | None = None) -> None:
        self.stack = stack
        self.gamepad = gamepad
        self.session = session
        self.keys = keys
        self.screen = screen
        self.redraw_period_s = redraw_period_s
        self._next_draw = -math.inf
        self.quit_reason = ""

    def cycle(self, now: float, stages) -> bool:
        with stages("keys"):
            self.session.on_keys(self.keys.read())
        if self.session.quit or self.keys.closed:
            self.quit_reason = "quit key" if self.session.quit else "end of input"
            self.stack.manual_twist = ZERO_TWIST
            self.stack.stop_motors()
            return False
        self.stack.manual_twist = self._command()
        self.stack.cycle(now, stages)
        if now >= self._next_draw:
            self._next_draw = now + self.redraw_period_s
            with stages("screen"):
                self.screen.draw(self.view(now))
        return True

    def _command(self):
        """The gamepad's sticks while its deadman button is held, else the keys' twist."""
        keys = self.session.command()
        if self.gamepad is None:
            return keys
        self.gamepad.poll()
        km = self.session.keymap
        pad = self.gamepad.command(km.linear_mps, km.angular_radps)
        return keys if pad is None else pad

    def view(self, now: float) -> View:
        st = self.stack
        rec = st.last_record
        est = st.localizer.estimate(now)
        pose = st.estimated_pose or est.pose  # the mapper's pose when mapping (its localiser is odometry)
        km = self.session.keymap
        return View(asked=st.manual_twist or ZERO_TWIST, sent=st.safety.last_command,
                    safety_cause=rec.safety_cause if rec is not None else "",
                    linear_mps=km.linear_mps, angular_radps=km.angular_radps,
                    deadman_s=self.session.deadman.timeout_s, deadman_expired=self.session.deadman_expired,
                    last_key=km.last_key, pose=pose,
                    localisation="localisation ok" if est.healthy else f"localisation: {est.reason}",
                    nearest=nearest_obstacle(st.scan),
                    note="" if self.gamepad is None else (self.gamepad.lost or
                          f"gamepad: deadman {'held' if self.gamepad.deadman_held else 'released'}"))
