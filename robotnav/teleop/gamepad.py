"""A gamepad through Linux's evdev (optional: ``pip install evdev``), with a deadman button.

The left stick drives (up: forward, sideways: strafe), the right stick's x turns, each scaled to
the teleop's current linear and angular speeds; nothing moves unless the deadman button (L1 by
default) is held. ``evdev`` is imported only when a gamepad is opened; the mapping itself takes
any device with ``read()`` (raising BlockingIOError when there is nothing new) and ``absinfo``.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Mapping

from robotnav.core.errors import DeviceError, UsageError
from robotnav.core.types import Twist2D

EV_KEY, EV_ABS = 1, 3  # linux/input-event-codes.h


@dataclasses.dataclass(frozen=True)
class GamepadLayout:
    forward_axis: str = "ABS_Y"     # pushed up reads negative
    strafe_axis: str = "ABS_X"      # pushed left reads negative: +y
    turn_axis: str = "ABS_RX"       # pushed left reads negative: counter-clockwise
    deadman_button: str = "BTN_TL"  # L1
    deadzone: float = 0.1


class Gamepad:
    def __init__(self, device: Any, codes: Mapping[str, int], layout: GamepadLayout | None = None) -> None:
        self.device = device
        self.layout = lay = layout or GamepadLayout()
        self._axes = {codes[name]: name for name in (lay.forward_axis, lay.strafe_axis, lay.turn_axis)}
        self._button = codes[lay.deadman_button]
        self._range: dict[int, tuple[float, float]] = {}
        for code in self._axes:
            info = device.absinfo(code)
            self._range[code] = (float(info.min), float(info.max))
        self.values = {name: 0.0 for name in self._axes.values()}
        self.deadman_held = False
        self.lost = ""

    def _normalise(self, code: int, raw: float) -> float:
        lo, hi = self._range[code]
        v = 0.0 if hi <= lo else (2.0 * (raw - lo) / (hi - lo) - 1.0)
        v = min(max(v, -1.0), 1.0)
        dz = self.layout.deadzone
        return 0.0 if abs(v) < dz else (v - dz * (1 if v > 0 else -1)) / (1.0 - dz)

    def poll(self) -> None:
        """Take every event that arrived since the last poll; a vanished device lets go."""
        if self.lost:
            return
        try:
            for ev in self.device.read():
                if ev.type == EV_ABS and ev.code in self._axes:
                    self.values[self._axes[ev.code]] = self._normalise(ev.code, ev.value)
                elif ev.type == EV_KEY and ev.code == self._button:
                    self.deadman_held = ev.value != 0
        except BlockingIOError:
            pass
        except OSError as e:  # unplugged, out of range
            self.lost = f"gamepad lost: {e.strerror or e}"
            self.deadman_held = False

    def command(self, linear_mps: float, angular_radps: float) -> Twist2D | None:
        """The sticks' twist while the deadman button is held; None otherwise."""
        if not self.deadman_held:
            return None
        lay, v = self.layout, self.values
        return Twist2D(-v[lay.forward_axis] * linear_mps, -v[lay.strafe_axis] * linear_mps,
                       -v[lay.turn_axis] * angular_radps)


def open_gamepad(path: str, layout: GamepadLayout | None = None) -> Gamepad:
    """The evdev device at ``path`` (e.g. /dev/input/event3)."""
    try:
        import evdev
    except ImportError:
        raise UsageError("--gamepad: needs the evdev package (pip install evdev)") from None
    try:
        dev = evdev.InputDevice(path)
    except OSError as e:
        raise DeviceError(f"--gamepad: {path}: {e.strerror or e}") from None
    try:
        return Gamepad(dev, evdev.ecodes.ecodes, layout)
    except (KeyError, OSError) as e:
        dev.close()
        raise DeviceError(f"--gamepad: {path} lacks the axes and button of the layout ({e})") from None
