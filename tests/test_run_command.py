"""`robotnav run`: SIGTERM stops the motors and exits 0; bad input gets one line and exit 2."""

import os
import signal
import subprocess
import sys
import time

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def _start(*args):
    return subprocess.Popen([sys.executable, "-m", "robotnav", "run", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})


def test_sigterm_stops_the_motors_first_and_exits_0():
    p = _start("--config", "config/sim.yaml", "--map", "config/maps/lab.yaml", "--goal", "6", "1.5",
               "--initial-pose", "1", "1", "0")
    lines = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # wait until the loop runs (start-up imports, JIT cache)
        line = p.stderr.readline()
        lines.append(line)
        if "mission: goal 1/1" in line or not line:
            break
    time.sleep(1.0)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=30)
    log = "".join(lines) + err
    assert p.returncode == 0, log
    assert "SIGTERM: stopping" in log and "run ended" in log


def _run(*args):
    return subprocess.run([sys.executable, "-m", "robotnav", "run", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_goal_outside_the_map_is_one_line_exit_2():
    r = _run("--config", "config/sim.yaml", "--map", "config/maps/lab.yaml", "--goal", "50", "1")
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "robotnav: goal 1 (50, 1) is outside the map config/maps/lab.yaml"]


def test_goal_without_a_map_and_bad_mission_are_one_line_exit_2(tmp_path):
    r = _run("--config", "config/sim.yaml", "--goal", "1", "1")
    assert r.returncode == 2 and "--map: required with --goal" in r.stderr and "Traceback" not in r.stderr
    bad = tmp_path / "m.yaml"
    bad.write_text("map: ../maps/lab.yaml\nwaypoints: []\n")
    r = _run("--config", "config/sim.yaml", "--mission", str(bad))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert f"{bad}: waypoints: expected at least one waypoint" in r.stderr
