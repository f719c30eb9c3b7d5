"""A teleop process on a pseudo-terminal, as a user runs it: keys written in, the screen it
redraws in place parsed back into blocks (one per redraw). Waits are on output events with
generous bounds."""

import os
import pty
import re
import signal
import sys
import threading
import time

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
TWIST = r"vx (?P<{p}vx>[-+.\d]+)\s+vy (?P<{p}vy>[-+.\d]+) m/s\s+wz (?P<{p}wz>[-+.\d]+) rad/s"
LINES = {
    "command": re.compile(r"^command\s+" + TWIST.format(p="a") + r"\s+\(key (?P<key>.*)\)"),
    "sent": re.compile(r"^sent\s+" + TWIST.format(p="s") + r"\s+safety: (?P<safety>.*)$"),
    "speeds": re.compile(r"^speeds\s+linear (?P<lin>[.\d]+) m/s\s+angular (?P<ang>[.\d]+) rad/s\s+deadman [.\d]+ s: (?P<deadman>\w+)"),
    "pose": re.compile(r"^pose\s+x (?P<x>[-+.\d]+)\s+y (?P<y>[-+.\d]+)\s+yaw (?P<yaw>[-+.\d]+) rad.*nearest obstacle (?:(?P<near>[.\d]+) m|none)"),
}
NUMERIC = {"avx", "avy", "awz", "svx", "svy", "swz", "lin", "ang", "x", "y", "yaw", "near"}


class Teleop:
    def __init__(self, args, env=None, command=("teleop",)):
        self.pid, self.fd = pty.fork()
        if self.pid == 0:  # the child: the teleop on the pty's slave side
            os.chdir(ROOT)
            os.execve(sys.executable, [sys.executable, "-m", "robotnav", *command, *args],
                      {**os.environ, **(env or {}), "PYTHONUNBUFFERED": "1"})
        self.text = ""
        self.blocks = []
        self._partial = {}
        self._cond = threading.Condition()
        self.eof = False
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self):
        pending = ""
        while True:
            try:
                data = os.read(self.fd, 65536)
            except OSError:
                data = b""
            with self._cond:
                if not data:
                    self.eof = True
                    self._cond.notify_all()
                    return
                chunk = data.decode(errors="replace")
                self.text += chunk
                pending += chunk
                *done, pending = pending.split("\n")
                for line in done:
                    self._parse(ANSI.sub("", line).strip("\r"))
                self._cond.notify_all()

    def _parse(self, line):
        for name, rx in LINES.items():
            m = rx.match(line)
            if m:
                self._partial.update({k: (float(v) if k in NUMERIC and v is not None else v)
                                      for k, v in m.groupdict().items()})
                if name == "pose":
                    self.blocks.append(dict(self._partial))
                    self._partial = {}
                return

    @property
    def last(self):
        with self._cond:
            return self.blocks[-1] if self.blocks else None

    def wait(self, pred, what, timeout_s=60.0):
        """The first new screen block for which ``pred(block)`` holds."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            seen = 0 if pred is None else len(self.blocks)
            while True:
                for b in self.blocks[seen:]:
                    if pred is None or pred(b):
                        return b
                seen = len(self.blocks)
                left = deadline - time.monotonic()
                if self.eof or left <= 0:
                    raise AssertionError(f"timed out waiting for {what}; screen:\n{self.text[-1500:]}")
                self._cond.wait(min(left, 0.5))

    def wait_blocks(self, n, timeout_s=60.0):
        """``n`` more redraws: the robot's time passing, counted in screens."""
        with self._cond:
            target = len(self.blocks) + n
        return self.wait(lambda b: len(self.blocks) >= target, f"{n} more screens", timeout_s)

    def press(self, keys):
        os.write(self.fd, keys.encode())

    def hold(self, key, pred, what, timeout_s=60.0):
        """Press ``key`` about every 0.1 s (a held key's auto-repeat) until a screen satisfies ``pred``."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            seen = len(self.blocks)
        while time.monotonic() < deadline:
            self.press(key)
            with self._cond:
                self._cond.wait(0.1)
                for b in self.blocks[seen:]:
                    if pred(b):
                        return b
                seen = len(self.blocks)
                if self.eof:
                    break
        raise AssertionError(f"timed out holding {key!r} for {what}; screen:\n{self.text[-1500:]}")

    def _reap(self, timeout_s):
        """The exit status once the process has ended within ``timeout_s``, else None."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.pid = 0
                self._thread.join(timeout=5)
                os.close(self.fd)
                return os.waitstatus_to_exitcode(status)
            time.sleep(0.05)
        return None

    def close(self, timeout_s=30.0):
        """Ctrl-C (SIGINT to the process, as the terminal sends it); the exit status."""
        if self.pid:
            try:
                os.kill(self.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
            code = self._reap(timeout_s)
            if code is not None:
                return code
            os.kill(self.pid, signal.SIGKILL)
            os.waitpid(self.pid, 0)
            self.pid = 0
            os.close(self.fd)
            raise AssertionError(f"teleop did not exit within {timeout_s} s of SIGINT")
        return None
