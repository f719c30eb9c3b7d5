"""The deadman: no key for ``timeout_s`` (0.5 s) means zero velocity, on an injected clock."""

from __future__ import annotations

import math

from robotnav.core.clock import Clock
from robotnav.core.types import ZERO_TWIST, Twist2D
from robotnav.teleop.keys import QUIT_KEYS, KeyMap

DEADMAN_S = 0.5


class Deadman:
    def __init__(self, clock: Clock, timeout_s: float = DEADMAN_S) -> None:
        if not timeout_s > 0:
            raise ValueError("timeout_s must be > 0")
        self.clock = clock
        self.timeout_s = float(timeout_s)
        self._last = -math.inf

    def feed(self) -> None:
        self._last = self.clock.now()

    def expired(self) -> bool:
        return self.clock.now() - self._last > self.timeout_s

    def age_s(self) -> float:
        return self.clock.now() - self._last


class TeleopSession:
    """Keys in, the twist to ask for out: the key map behind the deadman. A move key held down
    (the terminal's auto-repeat) keeps feeding the deadman; once it expires the direction is
    dropped too, so a late key repeat cannot restart an old motion by surprise."""

    def __init__(self, keymap: KeyMap, clock: Clock, deadman_s: float = DEADMAN_S) -> None:
        self.keymap = keymap
        self.deadman = Deadman(clock, deadman_s)
        self.quit = False
        self.keys_pressed = 0

    def on_key(self, key: str) -> None:
        if key in QUIT_KEYS:
            self.quit = True
            self.keymap.stop()
            return
        if self.keymap.press(key):
            self.keys_pressed += 1
            self.deadman.feed()

    def on_keys(self, keys: str) -> None:
        for k in keys:
            self.on_key(k)

    @property
    def deadman_expired(self) -> bool:
        return self.deadman.expired()

    def command(self) -> Twist2D:
        if self.quit or self.deadman.expired():
            self.keymap.stop()
            return ZERO_TWIST
        return self.keymap.twist()
