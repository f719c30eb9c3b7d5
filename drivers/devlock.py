"""One owner per device: exclusive locks that a second process sees, and who holds them.

Every lock here is a BSD ``flock`` (``LOCK_EX | LOCK_NB``), which the kernel drops when the holder
exits, however it exits: no stale lock files to clean up after a crash.

* A **serial port** is locked on the port itself, as pyserial's ``exclusive=True`` does
  (:func:`open_serial`), so a second robotnav, a second probe or any other program that opens
  the port exclusively is refused. A driver that closes and reopens its port to recover (a link
  timeout, a garbled reply) also holds a lock file for the configured port
  (:func:`claim_serial`) for its whole session, so another robotnav cannot take it in the gap.
* An **I2C device** shares its bus with others, so it is claimed per bus and address with a lock
  file (:func:`claim_i2c`) in a lock directory (``/run/lock`` when writable, else the system's
  temporary directory).

A refused opener gets :class:`DeviceBusy` (exit status 2, one line) naming the device and, where
``/proc/locks`` tells it, the process that holds it.
"""

from __future__ import annotations

import errno
import fcntl
import os
import pathlib
import tempfile
from typing import Any

from robotnav.core.errors import DeviceError

BUSY_ERRNOS = (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES)
DEFAULT_LOCK_DIR = "/run/lock"


class DeviceBusy(DeviceError):
    """Another process holds the device. Exit status 2: a usage problem, not a fault to retry."""

    exit_status = 2

    def __init__(self, what: str, device: str, holder: int | None) -> None:
        self.what, self.device, self.holder = what, device, holder
        by = f"process {holder}{_describe_pid(holder)}" if holder is not None else "another process"
        super().__init__(f"{what}: {device} is in use by {by}; stop it first")


def lock_holder(path: str | os.PathLike[str]) -> int | None:
    """The PID holding a flock (or POSIX lock) on the file ``path`` resolves to, from
    ``/proc/locks``; None if none is found (not Linux, or the holder is gone)."""
    try:
        st = os.stat(path)
        text = pathlib.Path("/proc/locks").read_text()
    except OSError:
        return None
    dev = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    for line in text.splitlines():
        # "1: FLOCK  ADVISORY  WRITE 1234 00:19:5 0 EOF" (a blocked waiter has "->" after the id)
        f = line.split()
        if len(f) >= 6 and f[1] != "->" and f[5] == dev and f[4].isdigit():
            return int(f[4])
    return None


def _describe_pid(pid: int | None) -> str:
    if pid is None:
        return ""
    try:
        raw = pathlib.Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return ""
    args = [a.decode(errors="replace") for a in raw.split(b"\0") if a]
    if not args:
        return ""
    cmd = " ".join(a if len(a) < 60 else a[:57] + "..." for a in args[:6])
    return f" ({cmd})"


def open_serial(what: str, port: str, **kwargs: Any):
    """``serial.Serial(port, exclusive=True, **kwargs)``; DeviceBusy if another process has it.

    Other failures (no such port, permissions) propagate as pyserial raises them.
    """
    import serial

    try:
        return serial.Serial(port, exclusive=True, **kwargs)
    except serial.SerialException as e:
        if e.errno in BUSY_ERRNOS:
            raise DeviceBusy(what, port, lock_holder(port)) from None
        raise


class FileLock:
    """An exclusive flock on a lock file, held until :meth:`release` (or the process ends).

    The holder's PID is written into the file as well, for people reading ``/run/lock``.
    """

    def __init__(self, path: str | os.PathLike[str], what: str, device: str) -> None:
        self.path = pathlib.Path(path)
        self.what, self.device = what, device
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> FileLock:
        if self._fd is not None:
            return self
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o664)
        except OSError as e:
            raise DeviceError(f"{self.what}: cannot create the lock file {self.path}: "
                              f"{e.strerror or e}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in BUSY_ERRNOS:
                raise DeviceBusy(self.what, self.device, lock_holder(self.path) or _pid_in(self.path)) from None
            raise DeviceError(f"{self.what}: cannot lock {self.path}: {e.strerror or e}") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            try:  # empty it first: a reader never sees a PID that no longer holds the lock
                os.ftruncate(fd, 0)
            except OSError:
                pass
            os.close(fd)

    def __enter__(self) -> FileLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def _pid_in(path: pathlib.Path) -> int | None:
    try:
        text = path.read_text().strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def lock_dir(configured: str | os.PathLike[str] | None = None) -> pathlib.Path:
    """The directory for lock files: ``configured`` if given, else /run/lock when it is a writable
    directory, else the system's temporary directory."""
    if configured:
        return pathlib.Path(configured)
    if os.path.isdir(DEFAULT_LOCK_DIR) and os.access(DEFAULT_LOCK_DIR, os.W_OK | os.X_OK):
        return pathlib.Path(DEFAULT_LOCK_DIR)
    return pathlib.Path(tempfile.gettempdir())


def claim_serial(what: str, port: str, directory: str | os.PathLike[str] | None = None) -> FileLock:
    """Claim serial ``port`` for this process across reopenings (DeviceBusy if another has it).

    The lock file is named after the configured path as given (absolute), not the tty it points
    at: a ``/dev/serial/by-id/...`` link vanishes while the adapter is unplugged and may point at
    another tty after a replug, and the claim must cover that gap. Another alias of the same tty
    is still refused by the port's own lock while the port is open."""
    name = os.path.abspath(port).strip("/").replace("/", "_") or "root"
    return FileLock(lock_dir(directory) / f"robotnav-serial-{name}.lock", what, port).acquire()


def claim_i2c(what: str, bus: int, address: int, directory: str | os.PathLike[str] | None = None) -> FileLock:
    """Claim I2C ``address`` on bus ``bus`` for this process (DeviceBusy if another has it)."""
    device = f"I2C bus {bus} address 0x{address:02X}"
    path = lock_dir(directory) / f"robotnav-i2c-{int(bus)}-0x{int(address):02x}.lock"
    return FileLock(path, what, device).acquire()
