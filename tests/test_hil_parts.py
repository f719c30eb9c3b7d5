"""The hardware-in-the-loop bridge's pieces, without real time (but one short pty test): the fault
file, the live world, the lidar, IMU and MCU feeds, the fault runner and observer, the derived
configurations, the comparison with the simulator and the command's refusals."""

from __future__ import annotations

import math
import pathlib
import threading

import numpy as np
import pytest

from drivers.base import DriverDeps
from drivers.imu.fake_smbus import FakeMpu9250
from drivers.imu.mpu9250 import Mpu9250
from drivers.motors.emulator import BoardConfig
from firmware_proto.catalog import catalog
from robotnav.cli import main
from robotnav.config import load_config
from robotnav.core.clock import SimClock
from robotnav.core.errors import ConfigError
from robotnav.core.types import Pose2D
from robotnav.hil.compare import END_ERROR_TOL_M, LOC_RMSE_TOL_M, agreement
from robotnav.hil.config import check_real_backends, hil_config, sim_twin_config
from robotnav.hil.faults import (
    Devices,
    Fault,
    FaultObserver,
    FaultPlan,
    FaultRunner,
    LidarSilence,
    McuUnplug,
    parse_faults,
    stopping_ok,
)
from robotnav.hil.live_world import ImuFeed, LidarFeed, LiveWorld, WorldFirmware
from robotnav.sim.scene import room
from robotnav.sim.world import RobotSpec, World

ROOT = pathlib.Path(__file__).resolve().parent.parent
SPEC = RobotSpec(0.18, "mecanum", 0.0485, 0.095, 0.105, 30.0, 1320)


def live_world(x=2.0, y=1.5, yaw=0.0):
    clock = SimClock()
    world = World(room(5.0, 4.0, 0.05), SPEC, Pose2D(x, y, yaw), t0=0.0)
    return LiveWorld(world, clock), clock


# --------------------------------------------------------------------------------- fault file
def _faults(tmp_path, text, name="faults.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_a_fault_file_parses_every_kind():
    plan = parse_faults({"faults": [
        {"kind": "lidar_silence", "at_s": 1, "duration_s": 2},
        {"kind": "lidar_garbage", "at_s": 4, "bytes": 100},
        {"kind": "lidar_desync", "at_s": 5},
        {"kind": "mcu_unplug", "at_s": 1, "duration_s": 1},
        {"kind": "mcu_corrupt", "at_s": 3, "duration_s": 1},
        {"kind": "mcu_version_mismatch", "at_s": 5, "duration_s": 1, "protocol_version": 7},
        {"kind": "i2c_errors", "at_s": 0.5, "duration_s": 3},
    ]}, "f.yaml")
    kinds = [f.kind for f in plan.faults]
    assert kinds == ["lidar_silence", "lidar_garbage", "lidar_desync", "mcu_unplug", "mcu_corrupt",
                     "mcu_version_mismatch", "i2c_errors"]
    assert plan.faults[4].spec.fraction == 0.01 and plan.faults[2].spec.drop_bytes == 3
    assert plan.needs_serial() == 4


@pytest.mark.parametrize("text, key, words", [
    ("faults: 3\n", "faults", "a list of faults"),
    ("fault: []\n", "(top level)", "one key, faults"),
    ("faults:\n  - {kind: lidar_nap, at_s: 1}\n", "faults[0].kind", "one of lidar_silence"),
    ("faults:\n  - {at_s: 1}\n", "faults[0].kind", "missing key"),
    ("faults:\n  - {kind: lidar_silence, duration_s: 1}\n", "faults[0].at_s", "missing key"),
    ("faults:\n  - {kind: mcu_unplug, at_s: 1, duration_s: -1}\n", "faults[0].duration_s", "> 0"),
    ("faults:\n  - {kind: lidar_desync, at_s: 1, drop_bytes: 5}\n", "faults[0].drop_bytes", "<= 4"),
    ("faults:\n  - {kind: i2c_errors, at_s: 1, duration_s: 1, color: red}\n", "faults[0].color", "known key"),
    (f"faults:\n  - {{kind: mcu_version_mismatch, at_s: 1, duration_s: 1, protocol_version: {catalog().protocol_version}}}\n",
     "faults[0].protocol_version", "other than the host's"),
    ("faults:\n  - {kind: mcu_unplug, at_s: 1, duration_s: 2}\n  - {kind: mcu_corrupt, at_s: 2, duration_s: 1}\n",
     "faults[1].at_s", "after faults[0]"),
])
def test_bad_fault_files_are_one_line_errors(tmp_path, text, key, words):
    from robotnav.hil.faults import load_faults

    p = _faults(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        load_faults(p)
    msg = str(ei.value)
    assert "\n" not in msg and msg.startswith(str(p)) and ei.value.key == key and words in msg


def test_a_fault_after_the_time_limit_is_refused():
    plan = parse_faults({"faults": [{"kind": "lidar_garbage", "at_s": 50}]}, "f.yaml")
    with pytest.raises(ConfigError, match=r"faults\[0\]\.at_s: expected a time before the scenario's time limit"):
        plan.check_within(45.0)


def test_the_command_refuses_bad_hil_arguments_in_one_line(tmp_path, capsys):
    bad = _faults(tmp_path, "faults:\n  - {kind: nap, at_s: 1}\n")
    cases = [
        (["sim", "lab_hil", "--hil", "--config", "sim"], "drivers.lidar.backend: expected rplidar"),
        (["sim", "lab_hil", "--hil-faults", str(bad)], "need --hil"),
        (["sim", "lab_hil", "--hil", "--realtime"], "--realtime"),
        (["sim", "lab_hil", "--hil", "--hil-faults", str(bad)], "faults[0].kind"),
        (["sim", "lab_hil", "--hil", "--hil-link", "can", "--hil-faults",
          str(_faults(tmp_path, "faults:\n  - {kind: mcu_corrupt, at_s: 1, duration_s: 1}\n", "c.yaml"))],
         "serial link only"),
    ]
    for argv, words in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("robotnav: ") and words in err[0], (argv, err)


# --------------------------------------------------------------------------------- the world
def test_the_live_world_is_stepped_to_the_clock_on_every_access():
    live, clock = live_world()
    clock.set(0.0555)
    with live.now() as w:
        assert w.steps == 5 and w.t == pytest.approx(0.05)
        w.set_wheel_command([10.0] * 4)
    clock.set(1.0)
    with live.now() as w:
        assert w.steps == 100 and w.pose.x > 2.1  # the command drove it from when it was given
    assert live.max_catch_up_steps == 95


def test_the_lidar_feed_casts_each_sample_at_its_own_time():
    live, clock = live_world(2.0, 2.0, 0.0)
    with live.now() as w:
        w.set_wheel_command([20.0] * 4)  # forward, towards the wall at x = 5
    clock.set(1.0)
    feed = LidarFeed(live, Pose2D(0.0, 0.0, 0.0), noise_frac=0.0, dropout_prob=0.0)
    with live.now() as w:
        xs = np.interp([0.5, 1.0], w.history(0.0)[:, 0], w.history(0.0)[:, 1])
    r = feed(np.zeros(2), np.array([0.5, 1.0]))  # straight ahead, at two times
    inner = 5.0 - 0.1  # the room's wall is 0.1 m thick
    assert r == pytest.approx(inner - xs, abs=0.03)
    assert r[0] - r[1] > 0.05  # later beam, closer wall: the motion is in the scan
    left = feed(np.array([math.pi / 2]), np.array([1.0]))[0]
    mirrored = LidarFeed(live, Pose2D(0.0, 0.0, 0.0), upside_down=True, noise_frac=0.0, dropout_prob=0.0)
    assert mirrored(np.array([-math.pi / 2]), np.array([1.0]))[0] == pytest.approx(left)


def test_the_imu_feed_through_the_real_driver_reads_the_worlds_motion():
    live, clock = live_world()
    with live.now() as w:
        w.set_wheel_command([-10.0, 10.0, -10.0, 10.0])  # turn on the spot, CCW
    clock.set(1.0)
    feed = ImuFeed(live)
    fake = FakeMpu9250(feed, clock=clock)
    imu = Mpu9250(Mpu9250.Params(reset_wait_s=0.0), DriverDeps(clock=clock, smbus=fake, threaded=False))
    imu.open()
    clock.set(1.02)
    (s,) = imu.read_samples()
    with live.now() as w:
        _, _, wz, _, _, yaw = w.motion_at([1.02])[0]
    assert wz > 1.0
    assert s.gyro[2] == pytest.approx(wz + feed.params.gyro_bias_radps[2], abs=0.01)
    assert s.accel[2] == pytest.approx(9.80665 + feed.params.accel_bias_mps2[2], abs=0.01)
    assert s.mag is None or np.linalg.norm(s.mag) > 1e-5


def test_the_imu_feed_answers_in_the_chips_frame_for_a_turned_mount():
    live, _ = live_world()
    flip = np.diag([1.0, -1.0, -1.0])  # the chip upside down (roll pi)
    a_base, g_base, _ = ImuFeed(live)(0.0)
    a_chip, g_chip, _ = ImuFeed(live, flip)(0.0)
    assert flip @ a_chip == pytest.approx(a_base) and flip @ g_chip == pytest.approx(g_base)


def _wheel_cmd(seq, w):
    cat = catalog()
    return cat.code("WHEEL_CMD"), cat.encode("WHEEL_CMD", {"seq": seq, "fl_radps": w[0], "fr_radps": w[1],
                                                           "rl_radps": w[2], "rr_radps": w[3]})


def test_the_world_firmware_drives_the_worlds_wheels_and_counts_them():
    live, clock = live_world()
    fw = WorldFirmware(BoardConfig(watchdog_ms=200), now=0.0, live=live)
    fw.handle(*_wheel_cmd(1, [5.0, 5.0, 5.0, 5.0]), now=0.0)
    for t in np.arange(0.01, 0.15, 0.01):  # commands keep coming: no watchdog
        clock.set(float(t))
        fw.handle(*_wheel_cmd(2, [5.0, 5.0, 5.0, 5.0]), now=float(t))
    with live.now() as w:
        assert w.wheel_command == [5.0] * 4
        angles = np.array(w.wheel_angles_rad())
    assert fw.snapshot()["counts"] == pytest.approx(np.floor(angles / (2 * math.pi) * 1320), abs=1)
    last_t, _, counts, speeds = fw.samples[-1]
    assert counts[0] > 0 and speeds[0] > 1.0  # the world's speeds, reported by the firmware
    # commands stop: the watchdog zeroes the world's wheels
    clock.set(0.5)
    fw.advance(0.5)
    with live.now() as w:
        assert w.wheel_command == [0.0] * 4
    assert fw.watchdog_trips == 1 and "watchdog" in fw.faults


def test_the_world_firmware_latches_an_estop_and_counts_from_zero_after_a_reboot():
    live, clock = live_world()
    fw = WorldFirmware(BoardConfig(), now=0.0, live=live)
    fw.handle(*_wheel_cmd(1, [5.0] * 4), now=0.0)
    clock.set(0.1)
    fw.advance(0.1)
    fw.inject_fault("estop")
    fw.handle(*_wheel_cmd(2, [5.0] * 4), now=0.1)
    fw.advance(0.102)
    with live.now() as w:
        assert w.wheel_command == [0.0] * 4  # latched: the command is refused
    assert fw.refused_commands == 1
    again = fw.rebooted(BoardConfig(protocol_version=42))
    assert isinstance(again, WorldFirmware) and again.snapshot()["counts"].tolist() == [0, 0, 0, 0]
    assert again._version == 42


# --------------------------------------------------------------------------------- faults at run time
class _SteppingClock(SimClock):
    """A clock whose waits jump time forward (the runner's thread never sleeps)."""

    def wait_until(self, t, stop):
        if stop.is_set():
            return False
        self.sleep_until(t)
        return True


class _Recorder:
    def __init__(self):
        self.calls = []

    def __getattr__(self, name):
        return lambda *a, **k: self.calls.append((name, a, k))


def test_the_runner_applies_and_clears_faults_in_time_order():
    lidar, mcu, bus = _Recorder(), _Recorder(), _Recorder()
    plan = FaultPlan((Fault("mcu_unplug", McuUnplug(at_s=2.0, duration_s=1.0)),
                      Fault("lidar_silence", LidarSilence(at_s=1.0, duration_s=3.0))))
    clock = _SteppingClock(10.0)
    runner = FaultRunner(plan, Devices(lidar, mcu, bus, BoardConfig()), clock, origin_s=10.0).start()
    runner._thread.join(timeout=10)
    runner.stop()
    assert [c[0] for c in lidar.calls] == ["go_silent", "resume"]
    assert [c[0] for c in mcu.calls] == ["disconnect", "reconnect"]
    assert runner.applied_at == [2.0, 1.0] and runner.cleared_at == [3.0, 4.0] and not runner.errors


def _observe(plan, applied, cleared, cycles, period=0.1):
    class R:
        pass
    runner = R()
    runner.applied_at, runner.cleared_at = applied, cleared
    obs = FaultObserver(plan, runner, period_s=period, timeouts_s={"lidar": 0.5, "motors": 0.2}, slack_s=0.1)
    for t, noticed, stopped in cycles:
        named = [d for d in ("lidar", "motors") if noticed.get(d)]
        obs.on_cycle(t, noticed, stopped, named[0] if stopped and named else None)
    return obs.report(True)


def test_the_observer_reports_notice_stop_and_resume():
    plan = FaultPlan((Fault("lidar_silence", LidarSilence(at_s=1.0, duration_s=1.0)),))
    cycles = [(round(1.0 + 0.1 * k, 3), {"lidar": 1.5 <= 1.0 + 0.1 * k < 2.3}, 1.5 <= 1.0 + 0.1 * k < 2.4)
              for k in range(20)]
    (d,) = _observe(plan, [1.0], [2.0], cycles)
    assert d["noticed_at_s"] == 1.5 and d["stopped_at_s"] == 1.5 and d["resumed_at_s"] == 2.4
    assert d["noticed_within_timeout"] and d["stopped_within_one_cycle"] and d["notice_limit_s"] == 0.7
    assert stopping_ok([d])


def test_the_observer_flags_a_late_notice_and_a_late_stop():
    plan = FaultPlan((Fault("lidar_silence", LidarSilence(at_s=1.0, duration_s=2.0)),))
    cycles = [(round(1.0 + 0.1 * k, 3), {"lidar": 1.0 + 0.1 * k >= 1.8}, 1.0 + 0.1 * k >= 2.05) for k in range(25)]
    (d,) = _observe(plan, [1.0], [3.0], cycles)
    assert d["noticed_at_s"] == 1.8 and not d["noticed_within_timeout"]  # 0.8 s > 0.5 + 0.1 + 0.1
    assert d["stopped_at_s"] == 2.1 and not d["stopped_within_one_cycle"]
    assert d["resumed_at_s"] is None and not stopping_ok([d])


# --------------------------------------------------------------------------------- configurations
def test_the_hil_config_keeps_the_robots_backends_and_points_them_at_the_emulators():
    robot = load_config(ROOT / "config/robot.yaml")
    h = hil_config(robot, lidar_port="/dev/pts/9", motors_port="/tmp/x/ttyMCU0")
    assert (h.drivers.lidar.backend, h.drivers.imu.backend, h.drivers.motors.backend) == ("rplidar", "mpu9250", "mcu_serial")
    assert h.drivers.lidar.params.port == "/dev/pts/9" and h.drivers.motors.params.port == "/tmp/x/ttyMCU0"
    assert h.safety == robot.safety and h.loop == robot.loop and h.source == robot.source
    c = hil_config(load_config(ROOT / "tests/data/hil_loaded.yaml"), lidar_port="p", can_channel="ch", link="can")
    assert c.drivers.motors.backend == "mcu_can" and c.drivers.motors.params.interface == "virtual"
    assert c.drivers.motors.params.channel == "ch" and c.drivers.motors.params.watchdog_s == 0.6
    assert c.drivers.motors.params.link_timeout_s == 0.4  # the config's, not CAN's default


def test_the_sim_twin_is_the_same_robot_on_sim_backends():
    robot = load_config(ROOT / "config/robot.yaml")
    t = sim_twin_config(robot, beams=200, rotation_hz=10.0)
    assert {getattr(t.drivers, f).backend for f in ("lidar", "imu", "motors")} == {"sim"}
    assert t.drivers.lidar.params.beams == 200 and t.loop == robot.loop and t.safety == robot.safety
    with pytest.raises(ConfigError, match="drivers.lidar.backend: expected rplidar"):
        check_real_backends(t)


def test_agreement_checks_each_tolerance():
    sim = {"reached": True, "collisions": 0, "end_error_m": 0.05, "loc_rmse_m": 0.01}
    assert agreement(dict(sim), sim)["agrees"]
    for change in ({"reached": False}, {"collisions": 1}, {"end_error_m": 0.05 + END_ERROR_TOL_M + 0.01},
                   {"loc_rmse_m": 0.01 + LOC_RMSE_TOL_M + 0.01}):
        a = agreement({**sim, **change}, sim)
        assert not a["agrees"], change
    # a loop the machine starved: localisation is not compared, and the report says why
    slow = {**sim, "loc_rmse_m": 0.5, "time_s": 10.0, "control_cycles": 40}
    a = agreement(slow, sim, rate_hz=10.0)
    assert a["agrees"] and "loc_rmse_within_tol" in a["not_checked"] and a["hil_loop_rate_fraction"] < 0.8
    kept = {**slow, "control_cycles": 100}
    assert not agreement(kept, sim, rate_hz=10.0)["agrees"]


# --------------------------------------------------------------------------------- per-beam timing
def test_the_real_lidar_driver_times_each_beam_as_the_emulator_measured_it():
    """Through the pty: the emulator's range is a clock of its own (1 m + 0.2 m/s), so each beam's
    range says when it was measured; the driver's stamp + time offset must say the same."""
    from drivers.lidar.emulator import RPLidarEmulator
    from drivers.lidar.rplidar_backend import RPLidarBackend
    from robotnav.hil.clock import MissionClock

    clock = MissionClock()
    emu = RPLidarEmulator(ranges_at=lambda d, t: 1.0 + 0.2 * np.asarray(t), clock=clock, tick_s=0.01).start()
    got = threading.Event()
    lidar = RPLidarBackend(RPLidarBackend.Params(port=emu.path), DriverDeps(clock=clock))
    try:
        lidar.open()
        scans = []
        for _ in range(100):  # a few revolutions (bounded: 10 s)
            s = lidar.next_scan(timeout_s=0.1)
            if s is not None:
                scans.append(s)
            if len(scans) >= 3:
                got.set()
                break
        assert got.is_set()
        s = scans[-1]
        ok = np.isfinite(s.ranges)
        measured_t = (s.ranges[ok] - 1.0) / 0.2
        stamped_t = s.stamp + s.time_offsets[ok]
        # timing from byte arrival on a loaded machine: within a few tens of ms, never a revolution
        assert np.median(np.abs(measured_t - stamped_t)) < 0.05
        assert np.ptp(measured_t) > 0.05  # the beams of one revolution span its time
    finally:
        lidar.close()
        emu.stop()


@pytest.mark.skipif(not pathlib.Path("/proc/self/fd").exists(), reason="Linux /proc needed")
def test_a_port_the_planner_child_inherited_can_be_reopened_after_the_parent_closes_it():
    """Found by HIL: the planner's forked child shared the MCU port's exclusive lock, so after a
    link timeout the driver's reconnect was refused as "in use by" its own process, forever."""
    import os

    import serial

    from robotnav.navigation.plan_process import ProcessPlanWorker, fork_available

    if not fork_available():
        pytest.skip("no fork")
    master, slave = os.openpty()
    path = os.ttyname(slave)
    port = serial.Serial(path, exclusive=True)
    worker = ProcessPlanWorker(False, 0.0, lambda grid, start, goal, dyn: "planned")
    try:
        assert worker.submit_plan(0.0, room(1.0, 1.0), (0.5, 0.5), (0.6, 0.6), ())
        answer = None
        for _ in range(500):  # the child is serving once it answered (bounded: 10 s)
            answer = worker.poll(0.0)
            if answer is not None:
                break
            threading.Event().wait(0.02)
        assert answer is not None and answer[0] == "planned"
        port.close()
        again = serial.Serial(path, exclusive=True)  # raised "Could not exclusively lock port"
        again.close()
    finally:
        worker.close()
        os.close(master)
        os.close(slave)


def test_each_fault_kind_acts_on_its_device_and_is_undone():
    from robotnav.hil.faults import KINDS

    expected = {  # kind: (device, calls on apply, calls on clear)
        "lidar_silence": ("lidar", ["go_silent"], ["resume"]),
        "lidar_garbage": ("lidar", ["inject_garbage"], []),
        "lidar_desync": ("lidar", ["drop_bytes"], []),
        "mcu_unplug": ("mcu", ["disconnect"], ["reconnect"]),
        "mcu_version_mismatch": ("mcu", ["disconnect", "reconnect"], ["disconnect", "reconnect"]),
        "i2c_errors": ("bus", ["unplug"], ["plug"]),
    }
    for kind, (dev, on, off) in expected.items():
        lidar, mcu, bus = _Recorder(), _Recorder(), _Recorder()
        devices = Devices(lidar, mcu, bus, BoardConfig())
        spec_cls = KINDS[kind]
        fields = {"at_s": 1.0, "duration_s": 1.0}
        f = Fault(kind, spec_cls(**{k: v for k, v in fields.items() if k in spec_cls.__dataclass_fields__}))
        devices.apply(f)
        target = {"lidar": lidar, "mcu": mcu, "bus": bus}[dev]
        assert [c[0] for c in target.calls] == on, kind
        target.calls.clear()
        devices.clear(f)
        assert [c[0] for c in target.calls] == off, kind
        others = [r for r in (lidar, mcu, bus) if r is not target]
        assert all(not r.calls for r in others), kind
    # the mismatch reboots as a board claiming the other version, and back as the right one
    mcu = _Recorder()
    devices = Devices(_Recorder(), mcu, _Recorder(), BoardConfig())
    f = Fault("mcu_version_mismatch", KINDS["mcu_version_mismatch"](at_s=1.0, duration_s=1.0, protocol_version=9))
    devices.apply(f)
    devices.clear(f)
    boards = [c[2]["board"] for c in mcu.calls if c[0] == "reconnect"]
    assert [b.protocol_version for b in boards] == [9, None]


def test_corrupt_bytes_are_flipped_on_the_serial_emulator_for_their_duration():
    from drivers.motors.emulator import LinkFaults
    from robotnav.hil.faults import McuCorrupt

    class Emu:
        faults = LinkFaults()

    emu = Emu()
    devices = Devices(_Recorder(), emu, _Recorder(), BoardConfig())
    f = Fault("mcu_corrupt", McuCorrupt(at_s=1.0, duration_s=1.0, fraction=0.02))
    devices.apply(f)
    assert emu.faults.flip_tx == emu.faults.flip_rx == 0.02
    devices.clear(f)
    assert emu.faults.flip_tx == emu.faults.flip_rx == 0.0


def test_a_stop_for_another_device_is_not_counted_for_a_fault():
    from robotnav.hil.faults import I2cErrors

    plan = FaultPlan((Fault("i2c_errors", I2cErrors(at_s=1.0, duration_s=2.0)),))
    # the IMU is failed from 1.2 s; the robot stops at 1.5 s for the (unrelated) motors
    cycles = [(round(1.0 + 0.1 * k, 3), {"imu": 1.2 <= 1.0 + 0.1 * k < 3.0, "motors": 1.5 <= 1.0 + 0.1 * k < 2.0},
               1.5 <= 1.0 + 0.1 * k < 2.0) for k in range(30)]
    (d,) = _observe(plan, [1.0], [3.0], cycles)
    assert d["noticed_at_s"] == 1.2 and d["stopped_at_s"] is None and not d["must_stop"]
    assert stopping_ok([d])  # nothing that must stop
