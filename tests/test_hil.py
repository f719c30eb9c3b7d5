"""Hardware in the loop, in real time: the robot's own backends (rplidar, mpu9250, mcu_serial /
mcu_can) run whole missions against the emulators the simulated world feeds.

These are the suite's real-time tests (~10-15 s each; about 45 s in all). They wait on events:
the mission ends when the stack reports the goal reached (or at the scenario's generous 45 s
limit), and the timeouts are those of tests/data/hil_loaded.yaml, the robot's config with
staleness and link timeouts that ride out a thread starved for a few hundred milliseconds.
"""

from __future__ import annotations

import json
import pathlib

import pytest

from robotnav.cli import main

ROOT = pathlib.Path(__file__).resolve().parent.parent
LOADED = str(ROOT / "tests/data/hil_loaded.yaml")

pytestmark = pytest.mark.timeout(240)


def _run(tmp_path, *extra) -> dict:
    out = tmp_path / "hil.json"
    assert main(["sim", "lab_hil", "--hil", "--config", LOADED, "--json", str(out), *extra]) == 0
    return json.loads(out.read_text())


def test_a_static_room_is_crossed_by_the_real_drivers_and_agrees_with_the_simulator(tmp_path):
    r = _run(tmp_path)
    h = r["hil"]
    assert r["reached"] and r["stack_outcome"] == "reached" and r["collisions"] == 0
    assert h["backends"] == {"lidar": "rplidar", "imu": "mpu9250", "motors": "mcu_serial"}
    c = h["driver_counters"]
    # the bytes went through the real decoders: ~1 kB per 200-beam revolution, ~40 B per MCU frame
    assert c["lidar"]["bytes_read"] >= 500 * c["lidar"]["scans"] > 0
    assert c["motors"]["frames"] > 100 and c["motors"]["bytes_read"] > 20 * c["motors"]["frames"]
    assert c["imu"]["samples"] > 100 and h["emulator_counters"]["i2c"]["mpu_read"] >= c["imu"]["samples"]
    a = h["agreement"]
    assert a["agrees"], a  # reached, no collision, end error and localisation RMSE within tolerance


def test_a_lidar_silence_and_an_mcu_unplug_stop_the_robot_which_resumes_and_finishes(tmp_path):
    faults = tmp_path / "faults.yaml"
    faults.write_text("faults:\n"
                      "  - {kind: lidar_silence, at_s: 2.5, duration_s: 1.5}\n"
                      "  - {kind: mcu_unplug, at_s: 5.5, duration_s: 1.0}\n")
    r = _run(tmp_path, "--hil-faults", str(faults), "--hil-no-compare")
    h = r["hil"]
    assert r["reached"] and r["collisions"] == 0
    silence, unplug = h["faults"]
    for f in (silence, unplug):
        assert f["must_stop"] and f["mission_completed"]
        assert f["noticed_within_timeout"], f
        assert f["stopped_within_one_cycle"], f
        assert f["resumed_at_s"] is not None and f["resumed_at_s"] >= f["cleared_at_s"], f
    assert h["stopping_ok"] and not h["fault_errors"]
    c = h["driver_counters"]
    assert c["lidar"].get("silence_restarts", 0) >= 1  # the driver restarted the silent scan
    assert c["motors"].get("reconnects", 0) >= 1  # and reopened the replugged MCU
    downs = [e for e in h["motors_link_events"] if e[1] == "down"]
    assert any(unplug["applied_at_s"] <= t <= unplug["cleared_at_s"] + 1.0 for t, _, _ in downs)


def test_the_can_backend_and_express_scans_run_the_mission_too(tmp_path):
    cfg = tmp_path / "express.yaml"
    cfg.write_text(pathlib.Path(LOADED).read_text().replace(
        "    port: /dev/rplidar", "    scan_mode: express\n    port: /dev/rplidar"))
    out = tmp_path / "hil.json"
    assert main(["sim", "lab_hil", "--hil", "--config", str(cfg), "--hil-link", "can",
                 "--hil-no-compare", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    h = r["hil"]
    assert r["reached"] and r["collisions"] == 0
    assert h["backends"]["motors"] == "mcu_can" and h["motors_link"] == "can virtual"
    assert h["lidar_scan_mode"] == "express" and h["lidar_beams_per_revolution"] == 400
    c = h["driver_counters"]
    assert c["motors"]["frames"] > 500 and c["lidar"]["bytes_read"] > 0
    assert h["emulator_counters"]["lidar"].get("cmd_express_scan", 0) >= 1


@pytest.mark.skipif(not pathlib.Path("/sys/class/net/vcan0").exists(),
                    reason="no vcan0 interface (modprobe vcan; ip link add vcan0 type vcan; ip link set up vcan0)")
def test_mcu_can_over_a_kernel_vcan_drives_the_worlds_wheels():
    import threading

    from drivers.base import DriverDeps
    from drivers.motors.emulator import BoardConfig, CanEmulator
    from drivers.motors.mcu_can import McuCan
    from robotnav.core.types import Pose2D
    from robotnav.hil.clock import MissionClock
    from robotnav.hil.live_world import LiveWorld, WorldFirmware
    from robotnav.sim.scene import room
    from robotnav.sim.world import RobotSpec, World

    clock = MissionClock()
    world = World(room(5.0, 4.0), RobotSpec(0.18, "mecanum", 0.0485, 0.095, 0.105, 30.0, 1320),
                  Pose2D(2.0, 2.0, 0.0), t0=clock.now())
    live = LiveWorld(world, clock)
    emu = CanEmulator(WorldFirmware(BoardConfig(), live=live), channel="vcan0", interface="socketcan").start()
    motors = McuCan(McuCan.Params(interface="socketcan", channel="vcan0", link_timeout_s=0.5, watchdog_s=0.6),
                    DriverDeps(clock=clock))
    moved = threading.Event()
    try:
        motors.open()
        for _ in range(200):  # bounded: 10 s
            motors.command([5.0] * 4)
            s = motors.latest_state()
            if s is not None and s.encoder_counts.min() > 100:
                moved.set()
                break
            clock.sleep_until(clock.now() + 0.05)
        assert moved.is_set()
        with live.now() as w:
            assert w.pose.x > 2.0
    finally:
        motors.close()
        emu.stop()
