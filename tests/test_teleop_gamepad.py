"""The gamepad mapping with a fake evdev device: the sticks drive only while the deadman button is
held; a vanished device lets go; evdev is imported only when a gamepad is opened."""

import collections
import importlib.util
import subprocess
import sys

import pytest

from robotnav.core.errors import UsageError
from robotnav.teleop.gamepad import EV_ABS, EV_KEY, Gamepad, open_gamepad

CODES = {"ABS_X": 0, "ABS_Y": 1, "ABS_RX": 3, "BTN_TL": 310}
Ev = collections.namedtuple("Ev", "type code value")
Info = collections.namedtuple("Info", "value min max fuzz flat resolution")


class FakePad:
    def __init__(self):
        self.pending = []
        self.gone = False

    def absinfo(self, code):
        return Info(128, 0, 255, 0, 0, 0)  # an 8-bit stick, centre 127.5

    def read(self):
        if self.gone:
            raise OSError(19, "No such device")
        if not self.pending:
            raise BlockingIOError
        out, self.pending = self.pending, []
        return iter(out)


def test_sticks_drive_only_while_the_deadman_button_is_held():
    dev = FakePad()
    pad = Gamepad(dev, CODES)
    dev.pending = [Ev(EV_ABS, 1, 0), Ev(EV_ABS, 0, 255)]  # left stick full up and full right
    pad.poll()
    assert pad.command(0.3, 1.0) is None  # not held: the keys drive
    dev.pending = [Ev(EV_KEY, 310, 1)]
    pad.poll()
    t = pad.command(0.3, 1.0)
    assert t.vx == pytest.approx(0.3) and t.vy == pytest.approx(-0.3) and t.wz == 0.0
    dev.pending = [Ev(EV_ABS, 3, 0), Ev(EV_ABS, 1, 128), Ev(EV_ABS, 0, 127)]  # right stick left; left centred
    pad.poll()
    t = pad.command(0.3, 1.0)
    assert (t.vx, t.vy) == (0.0, 0.0) and t.wz == pytest.approx(1.0)  # the deadzone swallows the centre
    dev.pending = [Ev(EV_KEY, 310, 0)]
    pad.poll()
    assert pad.command(0.3, 1.0) is None
    pad.poll()  # nothing new: BlockingIOError is no event
    assert pad.command(0.3, 1.0) is None and not pad.lost


def test_a_vanished_gamepad_lets_go():
    dev = FakePad()
    pad = Gamepad(dev, CODES)
    dev.pending = [Ev(EV_KEY, 310, 1), Ev(EV_ABS, 1, 0)]
    pad.poll()
    assert pad.command(0.2, 1.0).vx > 0
    dev.gone = True
    pad.poll()
    assert pad.command(0.2, 1.0) is None and "gamepad lost" in pad.lost


def test_evdev_is_imported_only_when_a_gamepad_is_opened(tmp_path):
    code = ("import sys, robotnav.teleop.gamepad, robotnav.commands.teleop, robotnav.teleop.local; "
            "print('evdev' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() == "False", r.stderr
    if importlib.util.find_spec("evdev") is None:
        with pytest.raises(UsageError, match="evdev"):
            open_gamepad(str(tmp_path / "event0"))
