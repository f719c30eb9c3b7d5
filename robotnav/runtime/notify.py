"""systemd's notification protocol (sd_notify(3)), spoken directly: a datagram of ``KEY=VALUE``
lines to the Unix socket named by ``$NOTIFY_SOCKET`` (a path, or ``@name`` for the abstract
namespace). Without ``$NOTIFY_SOCKET`` (not started by systemd) every call does nothing.

``$WATCHDOG_USEC`` (set by systemd from ``WatchdogSec=``) gives the watchdog timeout; a service
should ping at least twice per timeout. ``$WATCHDOG_PID``, when set, names the process meant to
ping: any other process (a forked child) stays silent.

Every call is one ``sendto``: cheap enough for the control loop, which calls it between cycles.
"""

from __future__ import annotations

import logging
import os
import socket
from typing import Mapping

log = logging.getLogger(__name__)


class Notifier:
    """Send ``READY=1``, ``WATCHDOG=1``, ``STATUS=...``, ``STOPPING=1`` to the service manager."""

    def __init__(self, address: str | None, watchdog_s: float | None = None) -> None:
        self.address = address or None
        self.watchdog_s = watchdog_s
        self._sock: socket.socket | None = None
        self._failed_logged = False
        self._last_status = ""

    @classmethod
    def from_environ(cls, environ: Mapping[str, str] | None = None) -> Notifier:
        env = os.environ if environ is None else environ
        address = env.get("NOTIFY_SOCKET") or None
        watchdog_s = None
        usec = env.get("WATCHDOG_USEC", "")
        pid = env.get("WATCHDOG_PID", "")
        if usec.isdigit() and int(usec) > 0 and (not pid or pid == str(os.getpid())):
            watchdog_s = int(usec) / 1e6
        return cls(address, watchdog_s)

    @property
    def enabled(self) -> bool:
        return self.address is not None

    @property
    def watchdog_interval_s(self) -> float | None:
        """How often to ping: half the watchdog timeout (sd_watchdog_enabled(3)); None without one."""
        return None if self.watchdog_s is None else self.watchdog_s / 2.0

    def send(self, **fields: str | int) -> bool:
        """One datagram with ``KEY=VALUE`` lines; True when it was sent. Never raises: a service
        manager that went away must not take the robot down with it (logged once)."""
        if self.address is None:
            return False
        text = "\n".join(f"{k}={str(v).replace(chr(10), ' ')}" for k, v in fields.items())
        addr = "\0" + self.address[1:] if self.address.startswith("@") else self.address
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.sendto(text.encode(), addr)
        except OSError as e:
            if not self._failed_logged:
                log.warning("sd_notify to %s failed: %s", self.address, e)
                self._failed_logged = True
            return False
        self._failed_logged = False
        return True

    def ready(self, status: str = "") -> bool:
        return self.send(READY=1, **({"STATUS": status} if status else {}))

    def watchdog(self) -> bool:
        return self.send(WATCHDOG=1)

    def status(self, text: str) -> bool:
        """``STATUS=`` (only when it changed: systemctl shows the latest line)."""
        if text == self._last_status:
            return False
        self._last_status = text
        return self.send(STATUS=text)

    def stopping(self, status: str = "") -> bool:
        return self.send(STOPPING=1, **({"STATUS": status} if status else {}))

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
