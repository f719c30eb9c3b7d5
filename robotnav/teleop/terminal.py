"""Keys from a terminal without echo or line buffering (cbreak: Ctrl-C still sends SIGINT, which
the Lifecycle turns into a clean stop), restored on exit; plain non-blocking reads otherwise."""

from __future__ import annotations

import os
import select
import termios
import tty


class KeyReader:
    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.is_tty = os.isatty(fd)
        self._saved: list | None = None
        self.closed = False

    def open(self) -> KeyReader:
        if self.is_tty:
            self._saved = termios.tcgetattr(self.fd)
            tty.setcbreak(self.fd)
        return self

    def restore(self) -> None:
        if self._saved is not None:
            try:
                termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            except termios.error:
                pass
            self._saved = None

    def read(self, timeout_s: float = 0.0) -> str:
        """The keys typed so far ('' if none within ``timeout_s``); at end of input, ``closed``."""
        if self.closed:
            return ""
        try:
            ready, _, _ = select.select([self.fd], [], [], max(timeout_s, 0.0))
            if not ready:
                return ""
            data = os.read(self.fd, 1024)
        except (OSError, ValueError):
            data = b""
        if not data:
            self.closed = True
            return ""
        return data.decode("utf-8", errors="ignore")

    def __enter__(self) -> KeyReader:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.restore()
