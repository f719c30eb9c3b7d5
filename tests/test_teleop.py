"""Teleop: the key map and the deadman on a fake clock, and the command itself on a pty against the
simulated robot in real time (keys in, the screen parsed back): forward is +x in base_link,
shifted keys strafe, the deadman stops the robot, the stop zone holds it in front of a wall."""

import math

import pytest
from teleop_pty import Teleop

from robotnav.core.clock import SimClock
from robotnav.core.types import ZERO_TWIST, Twist2D
from robotnav.teleop.deadman import TeleopSession
from robotnav.teleop.keys import MOVE_KEYS, KeyMap


def _session(clock, lin=0.2, ang=0.8, deadman_s=0.5):
    return TeleopSession(KeyMap(lin, ang, max_linear_mps=0.5, max_angular_radps=1.5), clock, deadman_s)


# the key map ------------------------------------------------------------------------------------
@pytest.mark.parametrize("key,expect", [
    ("i", (0.2, 0.0, 0.0)), (",", (-0.2, 0.0, 0.0)), ("j", (0.0, 0.0, 0.8)), ("l", (0.0, 0.0, -0.8)),
    ("u", (0.2, 0.0, 0.8)), ("o", (0.2, 0.0, -0.8)), ("m", (-0.2, 0.0, -0.8)), (".", (-0.2, 0.0, 0.8)),
    ("I", (0.2, 0.0, 0.0)), ("J", (0.0, 0.2, 0.0)), ("L", (0.0, -0.2, 0.0)), ("<", (-0.2, 0.0, 0.0)),
    ("U", (0.2, 0.2, 0.0)), ("O", (0.2, -0.2, 0.0)), ("M", (-0.2, 0.2, 0.0)), (">", (-0.2, -0.2, 0.0)),
])
def test_each_move_key_gives_the_teleop_twist_keyboard_direction(key, expect):
    s = _session(SimClock())
    s.on_key(key)
    t = s.command()
    assert (t.vx, t.vy, t.wz) == pytest.approx(expect)


def test_the_holonomic_keys_strafe_and_never_turn():
    for k in "UIOJLM<>":
        assert MOVE_KEYS[k][2] == 0
    assert {MOVE_KEYS[k][1] for k in "UIOJLM<>"} == {-1, 0, 1}


@pytest.mark.parametrize("stop", ["k", " ", "K"])
def test_k_and_space_stop(stop):
    s = _session(SimClock())
    s.on_key("i")
    assert s.command().vx > 0
    s.on_key(stop)
    assert s.command() == ZERO_TWIST


def test_speed_keys_scale_linear_angular_or_both_within_the_limits():
    s = _session(SimClock())
    km = s.keymap
    s.on_key("q")
    assert (km.linear_mps, km.angular_radps) == pytest.approx((0.22, 0.88))
    s.on_key("z")
    assert (km.linear_mps, km.angular_radps) == pytest.approx((0.198, 0.792))
    s.on_keys("w")
    assert (km.linear_mps, km.angular_radps) == pytest.approx((0.2178, 0.792))
    s.on_keys("x")
    assert km.angular_radps == pytest.approx(0.792)
    s.on_keys("e")
    assert km.linear_mps == pytest.approx(0.19602) and km.angular_radps == pytest.approx(0.8712)
    s.on_keys("c")
    assert km.angular_radps == pytest.approx(0.78408)
    s.on_keys("q" * 100)
    assert (km.linear_mps, km.angular_radps) == (0.5, 1.5)  # the robot's limits
    s.on_keys("z" * 500)
    assert km.linear_mps > 0 and km.angular_radps > 0
    s.on_keys("i")
    assert s.command().vx == pytest.approx(km.linear_mps)


def test_an_unknown_key_is_ignored_and_does_not_feed_the_deadman():
    clock = SimClock()
    s = _session(clock)
    s.on_key("i")
    clock.advance(0.3)
    s.on_keys("?#a\x1b[A")  # nothing of the layout (an arrow key's escape sequence included)
    assert s.command() == Twist2D(0.2, 0.0, 0.0)  # the direction is unchanged
    clock.advance(0.3)  # 0.6 s after 'i': the other keys did not keep it alive
    assert s.command() == ZERO_TWIST


# the deadman --------------------------------------------------------------------------------------
def test_no_key_for_half_a_second_means_zero_velocity():
    clock = SimClock(100.0)
    s = _session(clock)
    assert s.command() == ZERO_TWIST and s.deadman_expired  # nothing pressed yet
    s.on_key("i")
    assert s.command() == Twist2D(0.2, 0.0, 0.0)
    clock.advance(0.49)
    assert s.command() == Twist2D(0.2, 0.0, 0.0) and not s.deadman_expired
    s.on_key("i")  # the key held down: auto-repeat keeps it alive
    clock.advance(0.49)
    assert s.command().vx == pytest.approx(0.2)
    clock.advance(0.02)  # 0.51 s since the last key
    assert s.command() == ZERO_TWIST and s.deadman_expired


def test_after_the_deadman_the_old_direction_is_forgotten():
    clock = SimClock()
    s = _session(clock)
    s.on_key("J")
    clock.advance(1.0)
    assert s.command() == ZERO_TWIST
    s.on_key("q")  # a speed key after the expiry: live again, but no motion until a move key
    assert s.command() == ZERO_TWIST
    s.on_key("i")
    assert s.command().vx > 0 and s.command().vy == 0


def test_the_deadman_time_is_configurable_and_a_quit_key_stops():
    clock = SimClock()
    s = _session(clock, deadman_s=0.2)
    s.on_key("i")
    clock.advance(0.25)
    assert s.command() == ZERO_TWIST
    s.on_key("i")
    s.on_key("\x03")
    assert s.quit and s.command() == ZERO_TWIST


# on a pty against the simulated robot -------------------------------------------------------------
SIM = ["--config", "sim", "--map", "lab"]
START_TIMEOUT_S = 180  # imports, numba cache, the drivers opening: on a loaded machine
# real time on a pty, start-up included: well over pytest's 120 s default on a loaded machine
realtime = pytest.mark.timeout(420)


@pytest.fixture(scope="module")
def open_room():
    t = Teleop([*SIM, "--initial-pose", "1.5", "1.5", "0"])
    try:
        t.wait(lambda b: b.get("x") is not None, "the first screen", START_TIMEOUT_S)
        yield t
    finally:
        t.close()


def _stopped(b):
    return b["deadman"] == "stopped" and b["svx"] == b["svy"] == b["swz"] == 0.0


@realtime
def test_forward_key_drives_plus_x_in_base_link_and_the_deadman_stops_it(open_room):
    t = open_room
    b0 = t.wait(_stopped, "standing still")
    b1 = t.hold("i", lambda b: b["x"] > b0["x"] + 0.15, "0.15 m forward")
    assert b1["avx"] == pytest.approx(0.2) and b1["key"] == "i"
    assert abs(b1["y"] - b0["y"]) < 0.03 and abs(b1["yaw"] - b0["yaw"]) < 0.05  # straight ahead
    # no more keys: the deadman stops it, and it stays stopped
    b2 = t.wait(_stopped, "the deadman's stop", 30)
    b3 = t.wait_blocks(10)
    assert _stopped(b3) and math.hypot(b3["x"] - b2["x"], b3["y"] - b2["y"]) < 0.03
    # 0.5 s at 0.2 m/s plus braking after the last key; far less than holding on would give
    assert b2["x"] - b1["x"] < 0.2


@realtime
def test_shifted_keys_strafe(open_room):
    t = open_room
    b0 = t.wait(_stopped, "standing still")
    b1 = t.hold("J", lambda b: b["y"] > b0["y"] + 0.15, "0.15 m to the left")
    assert b1["avy"] == pytest.approx(0.2) and b1["avx"] == 0.0
    assert abs(b1["x"] - b0["x"]) < 0.03 and abs(b1["yaw"] - b0["yaw"]) < 0.05
    t.press("k")  # stop at once
    b2 = t.wait(lambda b: b["key"] == "k" and b["svy"] == 0.0, "the stop key", 30)
    b3 = t.hold("L", lambda b: b["y"] < b2["y"] - 0.1, "0.1 m to the right")
    assert b3["avy"] == pytest.approx(-0.2)


@realtime
def test_turn_key_turns_counter_clockwise(open_room):
    t = open_room
    b0 = t.wait(_stopped, "standing still")
    b1 = t.hold("j", lambda b: b["yaw"] > b0["yaw"] + 0.3, "0.3 rad counter-clockwise")
    assert math.hypot(b1["x"] - b0["x"], b1["y"] - b0["y"]) < 0.05


@realtime
def test_the_stop_zone_holds_the_robot_in_front_of_a_wall():
    # facing the lab's west wall (its face at x = 0.075) from 0.8 m, at the fastest forward speed
    t = Teleop([*SIM, "--initial-pose", "0.8", "1.0", str(math.pi), "--speed", "0.5"])
    try:
        b0 = t.wait(lambda b: b.get("x") is not None and b["near"] is not None, "the first scan", START_TIMEOUT_S)
        b1 = t.hold("i", lambda b: b["safety"].startswith("obstacle in stop zone"), "the stop zone", 60)
        assert b1["x"] < b0["x"] - 0.2  # it did drive towards the wall (forward is -x in the map here)
        # keep pushing forward for 40 more screens (4 s): it may creep up to the stop zone's
        # edge at a crawl (the zone shrinks with the speed) but never closer
        pushed = [t.hold("i", lambda b: True, "another screen") for _ in range(40)]
        assert all(b["avx"] == pytest.approx(0.5) for b in pushed)
        assert min(b["near"] for b in pushed) > 0.18  # the footprint (0.18 m) never touched the wall
        assert min(b["x"] for b in pushed) > 0.075 + 0.18
        assert max(b["svx"] for b in pushed[-10:]) < 0.15  # held to a crawl or a stop
        assert sum(b["safety"].startswith("obstacle in stop zone") for b in pushed) >= 5
        # backing away is allowed
        b2 = t.hold(",", lambda b: b["x"] > pushed[-1]["x"] + 0.05, "backing off")
        assert b2["svx"] < 0
    finally:
        assert t.close() == 0


# taking over a running service ------------------------------------------------------------------
@realtime
def test_teleop_takes_over_a_running_service_and_the_robot_stops_on_exit(tmp_path):
    import json
    import socket
    import subprocess
    import sys
    import time

    from teleop_pty import ROOT

    sock = tmp_path / "robotnav.sock"
    log = open(tmp_path / "serve.log", "w")
    serve = subprocess.Popen([sys.executable, "-m", "robotnav", "serve", "--config", "sim", "--map", "lab",
                              "--initial-pose", "1.5", "1.5", "0", "--socket", str(sock),
                              "--state-dir", str(tmp_path / "state")],
                             cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)

    def status():
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(10)
            s.connect(str(sock))
            s.sendall(b'{"cmd": "status"}\n')
            with s.makefile("rb") as f:
                return json.loads(f.readline())["status"]

    def wait_status(pred, what, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                st = status()
                if pred(st):
                    return st
            except (OSError, ValueError):
                pass
            assert serve.poll() is None, (tmp_path / "serve.log").read_text()
            time.sleep(0.1)
        raise AssertionError(f"timed out waiting for {what}: {(tmp_path / 'serve.log').read_text()[-2000:]}")

    t = None
    try:
        wait_status(lambda st: st["state"] == "idle", "the service ready", START_TIMEOUT_S)
        t = Teleop(["--config", "sim", "--socket", str(sock)])
        b0 = t.wait(lambda b: b.get("x") is not None, "the first screen", START_TIMEOUT_S)
        assert wait_status(lambda st: st["state"] == "teleop", "teleop to take over", 30)["teleop"]
        b1 = t.hold("i", lambda b: b["x"] > b0["x"] + 0.15, "0.15 m forward through the service")
        assert b1["svx"] > 0 and abs(b1["y"] - b0["y"]) < 0.05
        assert t.close() == 0  # Ctrl-C: teleop_end
        t = None
        wait_status(lambda st: st["state"] == "idle" and st["teleop"] is None, "the service idle again", 30)
        wait_status(lambda st: abs(st["speed"]["vx_mps"]) < 0.02, "the robot stopped", 30)
    finally:
        if t is not None:
            t.close()
        serve.send_signal(__import__("signal").SIGTERM)
        try:
            serve.wait(timeout=30)
        except subprocess.TimeoutExpired:
            serve.kill()
            serve.wait()
        log.close()


# bad input: one line, exit 2, nothing opened ---------------------------------------------------
@pytest.mark.parametrize("args,expect", [
    (["--speed", "0"], "--speed: expected a number > 0"),
    (["--deadman", "-1"], "--deadman: expected a number > 0"),
    ([*SIM, "--initial-pose", "4.0", "6.0", "0"], "obstacle"),  # inside the lab's cross wall
    (["--config", "sim", "--map", "no_such_map"], "--map"),
])
def test_bad_teleop_arguments_are_one_line_and_exit_2(args, expect, capsys):
    import logging
    import signal

    from robotnav import cli

    root = logging.getLogger()
    saved = root.handlers[:], root.level
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)}
    try:
        assert cli.main(["teleop", *args]) == 2
    finally:
        root.handlers[:], root.level = saved[0], saved[1]
        for s, h in handlers.items():
            signal.signal(s, h)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("robotnav: ") and expect in err[0], err
