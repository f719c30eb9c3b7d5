"""The real ``rplidar`` backend, through the real rplidar-roboticia library, against the emulator
on a pseudo-terminal. Each known defect of the library is injected and the recovery shown.

Waits are bounded waits on the pty (hardware-in-the-loop style); nothing asserts on timing.
"""

from __future__ import annotations

import errno
import math
import threading
import time

import numpy as np
import pytest
import rplidar

from drivers.base import DriverDeps
from drivers.lidar.emulator import RPLidarEmulator
from drivers.lidar.rplidar_backend import HardenedRPLidar, RPLidarBackend
from robotnav.core.clock import MonotonicClock
from robotnav.core.errors import DeviceError

FAST = dict(timeout_s=0.3, silence_restart_s=0.4, reset_wait_s=0.1, retry_backoff_s=0.05)


def wait_until(pred, timeout_s=5.0, poll_s=0.01):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(poll_s)
    return bool(pred())


@pytest.fixture
def emulator():
    made = []

    def make(**kw):
        kw.setdefault("reset_time_s", 0.05)
        emu = RPLidarEmulator(**kw).start()
        made.append(emu)
        return emu

    yield make
    for emu in made:
        emu.stop()


def backend(emu, **kw):
    return RPLidarBackend(RPLidarBackend.Params(port=emu.path, **{**FAST, **kw}), DriverDeps(MonotonicClock()))


def scans(b, n, timeout_s=3.0):
    out = []
    for _ in range(n):
        s = b.next_scan(timeout_s)
        assert s is not None, f"no revolution within {timeout_s} s; counters {b.counters()}"
        out.append(s)
    return out


def assert_matches_room(scan, emu, upside_down=False):
    """Beam ranges agree with the emulator's room at the beam directions."""
    dirs = -scan.angles if upside_down else scan.angles  # device-frame CCW direction of each beam
    expect = emu.ranges(dirs)
    both = np.isfinite(expect) & np.isfinite(scan.ranges)
    assert np.count_nonzero(both) > 0.8 * len(scan)
    close = np.abs(scan.ranges[both] - expect[both]) < 0.01
    assert np.mean(close) > 0.97  # edges of the pillar and corners may fall either side
    # the doorway gives no return: those beams are invalid, not zero-range obstacles
    assert 0 < np.count_nonzero(~scan.valid_mask()) < 0.2 * len(scan)


def reader_threads():
    return [t for t in threading.enumerate() if t.name == "rplidar-reader"]


@pytest.mark.parametrize("mode, per_rev", [("standard", 200), ("express", 400)])
def test_backend_reads_revolutions_from_the_emulator(emulator, mode, per_rev):
    emu = emulator()
    b = backend(emu, scan_mode=mode, mount_x_m=0.1, mount_yaw_rad=0.2)
    with b:
        info = b.info()
        assert info.model.startswith("RPLidar A1") and info.firmware == "1.29" and info.hardware == "7"
        got = scans(b, 5)
        for s in got:
            assert abs(len(s) - per_rev) <= 32
            assert_matches_room(s, emu)
            assert np.all(np.diff(s.time_offsets) > 0)
        # 10 Hz: the driver estimates the period from arrival times, which a loaded machine
        # bunches now and then; the median revolution is right
        assert np.median([s.time_offsets[-1] for s in got]) == pytest.approx(0.1, rel=0.25)
        for s in got:
            assert s.mount.x == 0.1 and s.mount.yaw == pytest.approx(0.2)
            assert np.all(s.angles > -math.pi) and np.all(s.angles <= math.pi)
        assert got[1].stamp > got[0].stamp
        h = b.health()
        assert h.ok and not h.stale
        assert emu.scanning == mode
    assert not reader_threads()  # joined on close
    assert wait_until(lambda: emu.scanning is None, 2.0)  # and the device was told to stop
    assert emu.commands["scan" if mode == "standard" else "express_scan"] == 1


def test_upside_down_mount_mirrors_the_beams(emulator):
    emu = emulator()
    with backend(emu, upside_down=True) as b:
        for s in scans(b, 2):
            assert_matches_room(s, emu, upside_down=True)


def test_a1_motor_by_dtr_on_a_pty_is_tolerated_and_counted(emulator):
    emu = emulator(model=0x18)
    with backend(emu) as b:
        scans(b, 1)
        assert b.counters().get("dtr_unsupported", 0) >= 1  # setDTR raised OSError(25) on the pty
    assert emu.commands["set_pwm"] == 0  # the A1 has no PWM motor command


def test_a2_motor_by_pwm(emulator):
    emu = emulator(model=0x28)
    with backend(emu, motor_pwm=600) as b:
        assert b.info().model.startswith("RPLidar A2")
        scans(b, 1)  # the A2 emulator measures nothing until its motor spins
        assert emu.pwm == 600
        assert "dtr_unsupported" not in b.counters()
    assert wait_until(lambda: emu.pwm == 0, 2.0)  # stopped on close


class _NoDtrPort:
    """A port whose DTR ioctl fails with a chosen errno."""

    def __init__(self, err):
        self.err = err

    @property
    def dtr(self):
        return True

    @dtr.setter
    def dtr(self, value):
        raise OSError(self.err, "ioctl failed")


def test_only_no_modem_line_errors_are_tolerated_on_dtr(emulator):
    emu = emulator()
    seen = []
    lidar = HardenedRPLidar(emu.path, timeout=0.3, count=seen.append)
    real = lidar._serial
    try:
        lidar._serial = _NoDtrPort(errno.EINVAL)
        lidar.start_motor()
        assert seen == ["dtr_unsupported"]
        lidar._serial = _NoDtrPort(errno.EIO)  # a real adapter that went away: must not be hidden
        with pytest.raises(OSError):
            lidar.start_motor()
    finally:
        lidar._serial = real
        lidar.disconnect()


def test_silent_device_times_out_goes_stale_and_scan_restarts(emulator):
    emu = emulator()
    with backend(emu) as b:
        scans(b, 1)
        emu.go_silent(1.2)
        assert wait_until(lambda: b.health().stale, 3.0)
        assert not b.health().ok
        assert wait_until(lambda: b.counters().get("silence_restarts", 0) >= 1, 3.0)
        # the device talks again: the restarted scan delivers fresh, correct revolutions
        s = b.next_scan(6.0)
        assert s is not None
        assert_matches_room(s, emu)
        assert wait_until(lambda: b.health().ok, 3.0)
        assert b.counters().get("restarts", 0) >= 1


def test_read_response_has_a_real_timeout(emulator):
    emu = emulator()
    lidar = HardenedRPLidar(emu.path, timeout=0.2)
    try:
        # the library's version loops on inWaiting() with a 1 ms sleep for ever; ours raises
        with pytest.raises(rplidar.RPLidarException, match="Timeout"):
            lidar._read_response(5)
    finally:
        lidar.disconnect()


def test_stray_bytes_mid_scan_resynchronise(emulator):
    emu = emulator()
    with backend(emu) as b:
        scans(b, 1)
        emu.inject_garbage(b"\x07\x11\x00")  # three bytes: every later packet is out of step
        assert wait_until(lambda: b.counters().get("resyncs", 0) >= 1, 3.0)
        for s in scans(b, 2):
            assert_matches_room(s, emu)
        assert b.counters().get("restarts", 0) >= 1


def test_input_buffer_overflow_drops_the_backlog(emulator):
    emu = emulator()
    # the silence restart is out of the way: with it 50 ms after the stall, a loaded machine
    # delivered the backlog late, the restart flushed it, and no overflow was ever seen
    with backend(emu, max_backlog_bytes=2048, silence_restart_s=30.0) as b:
        scans(b, 1)
        emu.hold(0.6)  # ~6900 bytes arrive at once (the pty keeps ~4 kB), as if the reader had stalled
        assert wait_until(lambda: b.counters().get("overflows", 0) >= 1, 10.0), b.counters()
        assert b.counters().get("silence_restarts", 0) == 0
        for s in scans(b, 2):
            assert_matches_room(s, emu)


def test_health_error_code_is_little_endian(emulator):
    emu = emulator()
    emu.set_health(1, 0x0102)  # a warning: the sensor still works
    with backend(emu) as b:
        assert b.device_health() == ("Warning", 0x0102)
        scans(b, 1)
    lidar = HardenedRPLidar(emu.path, timeout=0.3)
    try:
        assert lidar.get_health() == ("Warning", 0x0102)
        assert rplidar.RPLidar.get_health(lidar) == ("Warning", 0x0201)  # the library's byte swap
    finally:
        lidar.disconnect()


def test_health_error_is_reset_once(emulator):
    emu = emulator()
    emu.set_health(2, 0x1234)
    with backend(emu) as b:
        assert b.device_health() == ("Good", 0)
        scans(b, 1)
    assert emu.commands["reset"] == 1


def test_persistent_health_error_is_a_clear_device_error(emulator):
    emu = emulator()
    emu.set_health(2, 0x1234, sticky=True)
    b = backend(emu)
    with pytest.raises(DeviceError, match=r"health Error \(code 0x1234\)"):
        b.open()
    assert not reader_threads()


def test_replies_with_bytes_pending_raise_or_answer_never_return_a_string(emulator):
    emu = emulator()
    lidar = HardenedRPLidar(emu.path, timeout=0.3)
    try:
        emu.inject_garbage(12)
        assert wait_until(lambda: lidar._serial.in_waiting > 0, 2.0)
        assert isinstance(rplidar.RPLidar.get_info(lidar), str)  # the library's answer
        info = lidar.get_info()
        assert info["model"] == 0x18 and info["firmware"] == (1, 29)
        emu.inject_garbage(12)
        assert wait_until(lambda: lidar._serial.in_waiting > 0, 2.0)
        assert lidar.get_health() == ("Good", 0)
    finally:
        lidar.disconnect()


def test_incorrect_descriptor_start_is_recovered_by_reconnecting(emulator):
    emu = emulator()
    emu.corrupt_next_descriptor()
    with backend(emu) as b:
        assert b.info().serial == "0123456789ABCDEF0123456789ABCDEF"
        assert b.counters()["reconnects"] >= 1
        scans(b, 1)


def test_descriptor_length_mismatch_is_recovered_by_reconnecting(emulator):
    emu = emulator()
    emu.drop_bytes(27)  # the whole GET_INFO reply is lost: a short descriptor
    with backend(emu) as b:
        assert b.counters()["reconnects"] >= 1
        scans(b, 1)
    assert emu.stats["dropped_bytes"] == 27


def test_unclean_shutdown_device_still_scanning(emulator):
    emu = emulator(scanning_at_start=True)
    lib = rplidar.RPLidar(emu.path, timeout=0.3)
    try:  # the library alone: a string or "Incorrect descriptor starting bytes"
        try:
            got = lib.get_info()
        except rplidar.RPLidarException:
            got = None
        assert not isinstance(got, dict)
    finally:
        lib.disconnect()
    with backend(emu) as b:
        assert b.info().model.startswith("RPLidar A1")
        for s in scans(b, 2):
            assert_matches_room(s, emu)


def test_missing_port_is_a_device_error_naming_it():
    b = RPLidarBackend(RPLidarBackend.Params(port="/dev/does-not-exist-42", **FAST), DriverDeps(MonotonicClock()))
    with pytest.raises(DeviceError, match="/dev/does-not-exist-42"):
        b.open()


def test_slow_consumer_gets_the_newest_revolution(emulator):
    emu = emulator()
    with backend(emu) as b:
        first = b.next_scan(3.0)
        assert wait_until(lambda: b.counters().get("scans", 0) >= 4, 3.0)
        newest = b.next_scan(1.0)
        assert newest is b.latest_scan()
        assert newest.stamp - first.stamp > 0.25  # turns in between were skipped, not queued
