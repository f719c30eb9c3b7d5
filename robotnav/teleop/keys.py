"""The keyboard layout of ROS's teleop_twist_keyboard, with its holonomic keys for the mecanum base.

    u i o        forward-left-turn  forward  forward-right-turn
    j k l        turn left          stop     turn right
    m , .        back-right-turn    back     back-left-turn (teleop_twist_keyboard's signs)

    U I O / J K L / M < >   the same positions, strafing instead of turning (shift)
    q / z   all speeds x1.1 / x0.9      w / x   linear only      e / c   angular only
    k, K or space   stop

A move key sets a direction ``(x, y, th)`` in {-1, 0, 1}; the command is that direction times the
current linear and angular speed. Speeds stay within the robot's limits.
"""

from __future__ import annotations

import dataclasses
from types import MappingProxyType
from typing import Mapping

from robotnav.core.types import Twist2D

# (x, y, th): +x forward, +y left, +th counter-clockwise
MOVE_KEYS: Mapping[str, tuple[int, int, int]] = MappingProxyType({
    "u": (1, 0, 1), "i": (1, 0, 0), "o": (1, 0, -1),
    "j": (0, 0, 1), "l": (0, 0, -1),
    "m": (-1, 0, -1), ",": (-1, 0, 0), ".": (-1, 0, 1),
    # holonomic (shift): strafe
    "U": (1, 1, 0), "I": (1, 0, 0), "O": (1, -1, 0),
    "J": (0, 1, 0), "L": (0, -1, 0),
    "M": (-1, 1, 0), "<": (-1, 0, 0), ">": (-1, -1, 0),
})
STOP_KEYS = frozenset({"k", "K", " "})
# (linear factor, angular factor)
SPEED_KEYS: Mapping[str, tuple[float, float]] = MappingProxyType({
    "q": (1.1, 1.1), "z": (0.9, 0.9),
    "w": (1.1, 1.0), "x": (0.9, 1.0),
    "e": (1.0, 1.1), "c": (1.0, 0.9),
})
QUIT_KEYS = frozenset({"\x03", "\x04"})  # Ctrl-C, Ctrl-D (when the terminal does not turn them into signals)

HELP = ("u i o / j k l / m , . drive   U I O / J K L / M < > strafe   "
        "q/z all, w/x linear, e/c angular speeds   k or space stop   Ctrl-C quit")


@dataclasses.dataclass
class KeyMap:
    """The direction and the speeds; ``press(key)`` says whether the key meant anything."""

    linear_mps: float
    angular_radps: float
    max_linear_mps: float
    max_angular_radps: float
    min_linear_mps: float = 0.01
    min_angular_radps: float = 0.02
    direction: tuple[int, int, int] = (0, 0, 0)
    last_key: str = ""

    def __post_init__(self) -> None:
        self.linear_mps = self._clamp(self.linear_mps, self.min_linear_mps, self.max_linear_mps)
        self.angular_radps = self._clamp(self.angular_radps, self.min_angular_radps, self.max_angular_radps)

    @staticmethod
    def _clamp(v: float, lo: float, hi: float) -> float:
        return min(max(float(v), lo), hi)

    def press(self, key: str) -> bool:
        if key in MOVE_KEYS:
            self.direction = MOVE_KEYS[key]
        elif key in STOP_KEYS:
            self.direction = (0, 0, 0)
        elif key in SPEED_KEYS:
            fl, fa = SPEED_KEYS[key]
            self.linear_mps = self._clamp(self.linear_mps * fl, self.min_linear_mps, self.max_linear_mps)
            self.angular_radps = self._clamp(self.angular_radps * fa, self.min_angular_radps,
                                             self.max_angular_radps)
        else:
            return False
        self.last_key = key
        return True

    def stop(self) -> None:
        self.direction = (0, 0, 0)

    def twist(self) -> Twist2D:
        x, y, th = self.direction
        return Twist2D(x * self.linear_mps, y * self.linear_mps, th * self.angular_radps)
