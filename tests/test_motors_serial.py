"""Hardware-in-the-loop style: the real McuSerial driver against the MCU emulator on a pty.

Waits are bounded polls on the wall clock (the emulator is real-time "hardware"), generous so
that a loaded machine only makes them slower. The bounds the issue sets (motors stopped within
0.25 s of silence) are checked on the emulator firmware's own timestamps, not on how long the
test or a thread took.
"""

import math
import re
import time

import numpy as np
import pytest
from helpers import Commanding, last_command_applied, mcu_turned_rad, wait_for

from drivers.base import DriverDeps
from drivers.motors.emulator import BoardConfig, McuFirmware, SerialEmulator
from drivers.motors.mcu_serial import McuSerial
from robotnav.core.clock import MonotonicClock
from robotnav.core.configschema import Context, load_section
from robotnav.core.errors import ConfigError, DeviceError, ProtocolVersionMismatch

CPR = 1320




@pytest.fixture
def emu():
    e = SerialEmulator(McuFirmware(BoardConfig(counts_per_rev=CPR)), baud=1_000_000, seed=7)
    with e:
        yield e


def make_driver(path, **kw):
    kw.setdefault("link_timeout_s", 0.5)  # no link-down blips on a loaded machine (see test_motors_can)
    return McuSerial(McuSerial.Params(port=path, **kw),
                     DriverDeps(MonotonicClock(), counts_per_rev=CPR, max_wheel_speed_radps=30.0))


def drive(d, speeds, duration_s, rate_hz=20.0):
    t_end = time.monotonic() + duration_s
    while time.monotonic() < t_end:
        d.command(speeds)
        time.sleep(1.0 / rate_hz)


def test_commands_move_the_wheels_and_counts_are_consistent(emu):
    with make_driver(emu.path) as d:
        assert d.version().protocol == 1 and d.version().firmware == "1.0.0"
        wait_for(lambda: d.health().ok, what="first wheel state")
        first = d.latest_state()
        target = np.array([2 * math.pi, -2 * math.pi, math.pi, 0.0])
        with Commanding(d, target):
            # measured speeds follow the command (once the motor lag has settled)
            wait_for(lambda: np.allclose(d.latest_state().wheel_speeds_radps, target, atol=0.1), 10.0,
                     "the measured speeds to follow the command")
            wait_for(lambda: d.counters()["states"] > 40, 10.0, "wheel states")
            s = d.latest_state()
        # the host's counts are exactly samples the MCU produced, and agree with its speeds
        np.testing.assert_allclose(mcu_turned_rad(emu.firmware, first, s), (s.encoder_counts - first.encoder_counts)
                                   * 2 * math.pi / CPR, atol=3 * 2 * math.pi / CPR)
        assert first.stamp < s.stamp <= time.monotonic()
        st = d.status()
        assert st.mode == "driving" and st.battery_v == pytest.approx(12.0)
        # the MCU received the parameters the host configured
        assert emu.firmware.params["counts_per_rev"] == CPR and emu.firmware.params["watchdog_ms"] == 200
        assert d.counters().get("crc_errors", 0) == 0


# The bounds below are on the emulator's own timestamps (its firmware runs on logical time in
# 1 ms steps), so a loaded machine that delays a thread delays the whole timeline, not the result.
def test_watchdog_stops_the_motors_within_025_s_of_silence(emu):
    speeds = [6.0, 6.0, -6.0, -6.0]
    with make_driver(emu.path) as d:
        fw = emu.firmware
        with Commanding(d, speeds):
            wait_for(lambda: last_command_applied(fw, speeds), 5.0, "the wheels commanded")
            emu.faults.deaf = True  # the host -> MCU wire is cut while commands flow
            # (after the cut nothing is heard: last_feed stays; a stop after it is the watchdog's)
            wait_for(lambda: fw.stopped_times and fw.stopped_times[-1] > fw.last_feed, 5.0, "motors to stop")
        last_heard = fw.last_feed  # the last valid frame (a command or a heartbeat)
        trip = fw.trip_times[-1]
        assert last_heard < trip <= last_heard + 0.2 + 0.002  # 0.2 s of silence, not more
        assert trip - fw.cmd_t <= 0.2 + 0.002
        assert fw.stopped_times[-1] - last_heard <= 0.25
        assert np.all(np.abs(fw.snapshot()["omega"]) < 2.0)
        wait_for(lambda: d.status() is not None and "watchdog" in d.status().faults, 5.0, "watchdog bit")


def test_a_stalled_control_loop_stops_the_motors_despite_heartbeats(emu):
    last = [5.0, 5.0, 5.0, 5.5]
    with make_driver(emu.path) as d:
        fw = emu.firmware
        with Commanding(d, [5.0] * 4):
            wait_for(lambda: last_command_applied(fw, [5.0] * 4), 5.0, "the wheels commanded")
        d.command(last)  # the loop's last command, then it stalls (the link thread lives on)
        wait_for(lambda: last_command_applied(fw, last), 5.0, "the last command")
        wait_for(lambda: fw.stopped_times and fw.stopped_times[-1] > fw.cmd_t, 5.0, "motors to stop")
        wait_for(lambda: fw.last_feed > fw.cmd_t, 5.0, "a heartbeat after the last command")
        assert fw.trip_times[-1] - fw.cmd_t == pytest.approx(0.2, abs=0.003)
        assert fw.stopped_times[-1] - fw.cmd_t <= 0.25
        assert d.health().ok  # the link itself is fine


def test_disconnect_is_reported_and_the_link_recovers(emu):
    with make_driver(emu.path, reconnect_initial_s=0.02, reconnect_max_s=0.2) as d:
        drive(d, [3.0] * 4, 0.3)
        before = d.latest_state().encoder_counts.copy()
        t_pull = emu.disconnect()
        wait_for(lambda: not d.health().ok and [e for e in d.link_events() if e[1] == "down"], 5.0, "link down")
        t_down, _, reason = [e for e in d.link_events() if e[1] == "down"][-1]
        # a pulled pty is an I/O error at the next read or write (10 ms polls): no timeout is
        # waited for (the link timeout's own test is the CAN bus-off one)
        assert t_down >= t_pull and re.search(r"(read|write) failed", reason), reason
        assert "link down" in d.health().status
        d.command([3.0] * 4)  # refused while down, never queued for later
        assert d.counters()["commands_while_down"] >= 1
        time.sleep(0.2)
        emu.reconnect(reboot=True)  # the MCU lost power too: its counts restart at 0
        wait_for(lambda: d.counters().get("reconnects", 0) >= 1 and d.health().ok, 5.0, "link back up")
        assert d.counters()["reconnects"] == 1
        assert emu.firmware.params["counts_per_rev"] == CPR  # the handshake pushed the params again
        drive(d, [3.0] * 4, 0.3)
        assert emu.firmware.applied  # commands reach the rebooted MCU
        after = d.latest_state().encoder_counts
        assert np.all(after >= before)  # host counts continue; no jump back to 0
        assert np.all(after - before < 3.0 * 0.8 / (2 * math.pi) * CPR)


def test_one_percent_corrupted_bytes_no_corrupt_command_acted_on(emu):
    with make_driver(emu.path) as d:
        # the corruption starts once the link is up: the handshake sends each parameter once and
        # a corrupted answer fails the open (seen about 1 run in 5; noted, not this test's subject)
        emu.faults.flip_tx = emu.faults.flip_rx = 0.01
        sent = set()
        t_end = time.monotonic() + 2.0
        k = 0
        while time.monotonic() < t_end:
            w = np.array([k, -k, 2 * k, 100 - k], dtype=float) * 0.005  # distinct, on the wire grid
            sent.add(tuple(np.round(w, 3)))
            d.command(w)
            k += 1
            time.sleep(0.05)
        c = d.counters()
        emitted = len(emu.firmware.samples)  # the wheel states the MCU sent in the meantime
        applied = list(emu.firmware.applied)
        mcu_counts = {cnt for _, _, cnt, _ in emu.firmware.samples}
        state = d.latest_state()
    assert emu.counters["rx_flipped_bytes"] > 0 and emu.counters["tx_flipped_bytes"] > 0
    # corrupt frames were caught on both sides ...
    assert c.get("crc_errors", 0) + c.get("cobs_errors", 0) + c.get("bad_length_errors", 0) > 0
    assert c.get("mcu_rx_errors", 0) > 0
    # ... and none was acted on: every applied command is one the host sent, exactly
    assert applied and all(tuple(np.round(w, 3)) in sent for _, _, w in applied)
    # throughput degrades gracefully: most commands and most states still get through (counted
    # against what was put on each wire: a loaded machine can stall a write past its timeout,
    # and a link that went down and came back offsets the host's counts from the MCU's)
    transmitted = c["commands"] - c.get("commands_while_down", 0)
    assert len(applied) >= 0.6 * transmitted
    assert c["states"] >= 0.4 * emitted and emitted > 50
    if not c.get("reconnects", 0):
        assert tuple(state.encoder_counts) in mcu_counts


def test_version_mismatch_is_refused_with_both_versions():
    fw = McuFirmware(BoardConfig(protocol_version=2))
    with SerialEmulator(fw, baud=1_000_000) as e:
        d = make_driver(e.path)
        with pytest.raises(ProtocolVersionMismatch) as ei:
            d.open()
        msg = str(ei.value)
        assert "version 2" in msg and "speaks 1" in msg
        assert not fw.applied
        d.close()


def test_estop_latches_until_cleared_and_latched_faults_are_reported(emu):
    with make_driver(emu.path) as d:
        drive(d, [4.0] * 4, 0.2)
        assert d.estop()
        wait_for(lambda: "estop" in d.health().status, 10.0, "e-stop reported")
        assert not d.health().ok
        n = len(emu.firmware.applied)
        drive(d, [4.0] * 4, 0.2)
        assert len(emu.firmware.applied) == n  # refused while latched
        assert np.all(np.abs(emu.firmware.snapshot()["omega"]) < 0.5)
        d.clear_faults(["estop"])
        wait_for(lambda: d.health().ok, 10.0, "e-stop cleared")
        drive(d, [4.0] * 4, 0.2)
        assert len(emu.firmware.applied) > n
        emu.firmware.inject_fault("overcurrent")
        wait_for(lambda: "overcurrent" in d.health().status, 10.0, "latched fault reported")


def test_a_silent_mcu_is_link_down_and_handshakes_again_when_it_talks(emu):
    with make_driver(emu.path, reconnect_initial_s=0.02, reconnect_max_s=0.1) as d:
        wait_for(lambda: d.health().ok, what="link up")
        emu.faults.silent = True
        wait_for(lambda: not d.health().ok, 10.0, "link down")
        assert "no data" in d.health().status or "stale" in d.health().status
        emu.faults.silent = False
        wait_for(lambda: d.counters().get("reconnects", 0) >= 1 and d.health().ok, 10.0, "link back up")


def test_set_param_round_trip_and_refusal(emu):
    with make_driver(emu.path) as d:
        assert d.set_param("pid_kp", 4000) == 4000
        assert emu.firmware.params["pid_kp"] == 4000
        with pytest.raises(DeviceError, match="out_of_range"):
            d.set_param("watchdog_ms", 1)


def test_open_fails_with_one_clear_line_when_nothing_is_there(tmp_path):
    d = make_driver(str(tmp_path / "ttyNOPE"), handshake_timeout_s=0.1)
    with pytest.raises(DeviceError) as ei:
        d.open()
    assert "ttyNOPE" in str(ei.value) and "\n" not in str(ei.value)


def test_an_mcu_that_never_answers_fails_the_open(emu):
    emu.faults.silent = True
    d = make_driver(emu.path, handshake_timeout_s=0.2)
    with pytest.raises(DeviceError, match="no answer"):
        d.open()


def test_params_validate_the_robot_config_and_reject_bad_values(repo_root):
    import yaml

    data = yaml.safe_load((repo_root / "config" / "robot.yaml").read_text())["drivers"]["motors"]
    assert data.pop("backend") == "mcu_serial"
    p = load_section(McuSerial.Params, data, Context("config/robot.yaml"), "drivers.motors")
    assert p.port == "/dev/robotnav-mcu" and p.baud == 115200  # named by config/udev
    with pytest.raises(ConfigError) as ei:
        load_section(McuSerial.Params, {"heartbeat_hz": 2.0}, Context("robot.yaml"), "drivers.motors")
    assert "drivers.motors.heartbeat_hz" in str(ei.value)
    with pytest.raises(ConfigError, match="drivers.motors.baud"):
        load_section(McuSerial.Params, {"baud": -1}, Context("robot.yaml"), "drivers.motors")

