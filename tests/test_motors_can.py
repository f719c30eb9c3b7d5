"""The real McuCan driver against the MCU emulator on python-can's in-process virtual bus,
including python-can's failure modes (dead Notifier thread, send errors, ENOBUFS)."""

import errno
import itertools
import math
import re
import threading
import time

import can
import numpy as np
import pytest
from helpers import Commanding, last_command_applied, mcu_turned_rad, wait_for

from drivers.base import DriverDeps
from drivers.motors.emulator import BoardConfig, CanEmulator, McuFirmware
from drivers.motors.mcu_can import McuCan
from robotnav.core.clock import MonotonicClock
from robotnav.core.errors import ProtocolVersionMismatch

CPR = 1320
_channels = itertools.count()




@pytest.fixture
def channel():
    return f"test-mcu-can-{next(_channels)}"


def emulator(channel, node=1, **board):
    return CanEmulator(McuFirmware(BoardConfig(node_id=node, counts_per_rev=CPR, **board)), channel=channel)


# A loaded machine can hold a thread off the CPU for tens of milliseconds: with the 60 ms default
# the link would go down now and then in tests that are not about it (and the bus-off test could
# not tell its disconnect from such a blip). The timeout's own test sets it explicitly.
LINK_TIMEOUT_S = 0.5


def make_driver(channel, node=1, bus_factory=None, **kw):
    kw.setdefault("link_timeout_s", LINK_TIMEOUT_S)
    return McuCan(McuCan.Params(interface="virtual", channel=channel, node_id=node, **kw),
                  DriverDeps(MonotonicClock(), counts_per_rev=CPR, max_wheel_speed_radps=30.0,
                             can_bus_factory=bus_factory))


def drive(d, speeds, duration_s, rate_hz=20.0):
    t_end = time.monotonic() + duration_s
    while time.monotonic() < t_end:
        d.command(speeds)
        time.sleep(1.0 / rate_hz)


class FaultPlan:
    def __init__(self):
        self.recv_error = False
        self.send_errno = None
        self.buses = 0


class FlakyBus(can.BusABC):
    """A virtual bus whose receive can fail (the Notifier thread dies) and whose send can raise."""

    def __init__(self, channel, plan):
        self._inner = can.Bus(interface="virtual", channel=channel)
        self.plan = plan
        plan.buses += 1
        super().__init__(channel=channel)
        self.channel_info = f"flaky {channel}"

    def _recv_internal(self, timeout):
        if self.plan.recv_error:
            self.plan.recv_error = False
            raise can.CanOperationError("adapter went away")
        return self._inner.recv(timeout), False

    def send(self, msg, timeout=None):
        if self.plan.send_errno is not None:
            raise can.CanOperationError("Failed to transmit: simulated", self.plan.send_errno)
        self._inner.send(msg, timeout)

    def shutdown(self):
        self._inner.shutdown()
        super().shutdown()


def test_two_controllers_share_a_bus_and_counts_are_consistent(channel):
    with emulator(channel, node=1) as e1, emulator(channel, node=2) as e2:
        with make_driver(channel, node=1) as d1, make_driver(channel, node=2) as d2:
            assert d1.version().node_id == 1 and d2.version().node_id == 2
            wait_for(lambda: d1.health().ok and d2.health().ok, what="both links up")
            first = d1.latest_state()
            w1, w2 = [2 * math.pi, 0.0, -2 * math.pi, math.pi], [-1.0] * 4
            with Commanding(d1, w1), Commanding(d2, w2):
                for d, w in ((d1, w1), (d2, w2)):
                    wait_for(lambda d=d, w=w: np.allclose(d.latest_state().wheel_speeds_radps, w, atol=0.1),
                             10.0, "the measured speeds to follow the command")
                s1, s2 = d1.latest_state(), d2.latest_state()
            assert tuple(s1.encoder_counts) in {c for _, _, c, _ in e1.firmware.samples}
            assert tuple(s2.encoder_counts) in {c for _, _, c, _ in e2.firmware.samples}
            assert all(w == pytest.approx((-1.0,) * 4) for _, _, w in e2.firmware.applied)
            # each host's counts agree with what its own MCU's speeds integrate to
            turned = (s1.encoder_counts - first.encoder_counts) * 2 * math.pi / CPR
            np.testing.assert_allclose(mcu_turned_rad(e1.firmware, first, s1), turned, atol=3 * 2 * math.pi / CPR)
            assert turned[0] > 0.1  # it did turn: the comparison can fail


def test_bus_off_is_reported_after_the_link_timeout_and_recovers(channel):
    with emulator(channel) as e, make_driver(channel, reconnect_initial_s=0.02, reconnect_max_s=0.1) as d:
        drive(d, [2.0] * 4, 0.2)
        t_off = e.disconnect()
        wait_for(lambda: [ev for ev in d.link_events() if ev[1] == "down" and ev[0] >= t_off], 10.0, "link down")
        t_down, _, reason = [ev for ev in d.link_events() if ev[1] == "down" and ev[0] >= t_off][0]
        # the link's own decision: down once link_timeout_s passed without a frame (polled every
        # 10 ms: with the 0.06 s default, reported within 100 ms); how soon the thread got to run
        # on a loaded machine is not this test's business
        timeout_s = LINK_TIMEOUT_S
        m = re.search(r"no data from the motor controller for ([0-9.]+) s", reason)
        assert m and float(m.group(1)) >= timeout_s, reason  # (printed to the millisecond)
        assert t_down >= t_off
        e.reconnect()
        wait_for(lambda: d.health().ok, 10.0, "link back up")
        n = len(e.firmware.applied)
        drive(d, [2.0] * 4, 0.2)
        assert len(e.firmware.applied) > n


def test_a_dead_notifier_thread_is_link_down_and_the_bus_is_reopened(channel):
    plan = FaultPlan()
    with emulator(channel) as e, make_driver(channel, bus_factory=lambda: FlakyBus(channel, plan),
                                             reconnect_initial_s=0.02) as d:
        wait_for(lambda: d.health().ok, what="link up")
        plan.recv_error = True
        wait_for(lambda: [ev for ev in d.link_events() if "receive thread" in ev[2]], 10.0, "dead notifier seen")
        wait_for(lambda: d.counters().get("reconnects", 0) >= 1 and d.health().ok, 10.0, "link back up")
        assert plan.buses >= 2
        drive(d, [1.0] * 4, 0.2)
        assert e.firmware.applied


def test_enobufs_is_link_down_with_a_hint_and_recovers(channel):
    plan = FaultPlan()
    with emulator(channel), make_driver(channel, bus_factory=lambda: FlakyBus(channel, plan),
                                        reconnect_initial_s=0.02, reconnect_max_s=0.05) as d:
        wait_for(lambda: d.health().ok, what="link up")
        plan.send_errno = errno.ENOBUFS
        d.command([1.0] * 4)
        assert not d.health().ok  # reported at once, from the caller's thread
        assert "ENOBUFS" in d.health().status and "acknowledges" in d.health().status
        plan.send_errno = None
        wait_for(lambda: d.health().ok, 10.0, "link back up")


def test_other_send_errors_are_counted_and_three_in_a_row_are_link_down(channel):
    plan = FaultPlan()
    with emulator(channel), make_driver(channel, bus_factory=lambda: FlakyBus(channel, plan),
                                        reconnect_initial_s=0.5) as d:
        wait_for(lambda: d.health().ok, what="link up")
        plan.send_errno = errno.EIO
        d.command([1.0] * 4)
        assert d.counters()["send_errors"] >= 1
        wait_for(lambda: not d.health().ok, 10.0, "link down after repeated send errors")
        assert "sends failed in a row" in d.health().status
        plan.send_errno = None


def test_watchdog_over_can(channel):
    with emulator(channel) as e, make_driver(channel) as d:
        fw = e.firmware
        with Commanding(d, [6.0] * 4):  # the wire is cut while commands flow
            wait_for(lambda: last_command_applied(fw, [6.0] * 4), 10.0, "the wheels commanded")
            e.faults.deaf = True
            wait_for(lambda: fw.stopped_times and fw.stopped_times[-1] > fw.last_feed, 10.0, "motors to stop")
        # on the emulator firmware's own clock
        assert fw.stopped_times[-1] - fw.last_feed <= 0.25


def test_version_mismatch_over_can(channel):
    with emulator(channel, protocol_version=9):
        d = make_driver(channel)
        with pytest.raises(ProtocolVersionMismatch, match="version 9.*speaks 1"):
            d.open()
        d.close()


def test_driver_threads_are_joined_on_close(channel):
    with emulator(channel):
        before = set(threading.enumerate())
        with make_driver(channel) as d:
            wait_for(lambda: d.health().ok, what="link up")
            assert len(set(threading.enumerate()) - before) == 2  # link thread + notifier
        time.sleep(0.05)
        assert not (set(threading.enumerate()) - before)
