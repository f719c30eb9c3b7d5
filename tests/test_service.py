"""``robotnav serve`` end to end: the simulated robot in real time as a subprocess, on a socket in
a temp directory, with a datagram socket standing in for systemd's NOTIFY_SOCKET. The client
commands run as subprocesses too, as a user would run them.

Every wait is on an event (a datagram, a reply, a process exit) with a generous bound.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
START = (1.0, 1.0, 0.0)      # free, in the lab's south-west room
NEAR_GOAL = (1.5, 1.0)       # half a metre east: a few seconds in real time
FAR_GOAL = (1.0, 4.5)        # past block 1: long enough to cancel on the way
IN_WALL = (4.0, 6.0)         # in the wall across the lab


class FakeSystemd:
    """A datagram socket standing in for systemd's notification socket."""

    def __init__(self, path):
        self.path = str(path)
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.settimeout(0.2)
        self.messages = []
        self.cond = threading.Condition()
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self):
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            with self.cond:
                self.messages.append(data.decode())
                self.cond.notify_all()

    def count(self, line):
        with self.cond:
            return sum(line in m.splitlines() for m in self.messages)

    def wait_for(self, line, n=1, timeout_s=60.0):
        with self.cond:
            ok = self.cond.wait_for(lambda: sum(line in m.splitlines() for m in self.messages) >= n, timeout_s)
        assert ok, f"no {n} x {line!r} within {timeout_s} s; got {self.messages[-5:]}"

    def close(self):
        self._stop.set()
        self.thread.join()
        self.sock.close()


class Served:
    def __init__(self, proc, sock, systemd, state_dir):
        self.proc, self.sock, self.systemd, self.state_dir = proc, sock, systemd, state_dir

    def client(self, *args, timeout=90):
        return subprocess.run([sys.executable, "-m", "robotnav", *args, "--socket", str(self.sock)],
                              cwd=ROOT, capture_output=True, text=True, timeout=timeout)

    def request(self, obj, timeout=10.0):
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.settimeout(timeout)
            s.connect(str(self.sock))
            s.sendall(json.dumps(obj).encode() + b"\n")
            with s.makefile("rb") as f:
                return json.loads(f.readline())

    def status(self):
        reply = self.request({"cmd": "status"})
        assert reply["ok"], reply
        return reply["status"]

    def wait_status(self, pred, what, timeout_s=60.0):
        deadline = time.monotonic() + timeout_s
        st = None
        while time.monotonic() < deadline:
            st = self.status()
            if pred(st):
                return st
            time.sleep(0.1)
        raise AssertionError(f"timed out waiting for {what}; last status {st}")


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    d = tmp_path_factory.mktemp("svc")
    systemd = FakeSystemd(d / "notify.sock")
    sock = d / "robotnav.sock"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "NOTIFY_SOCKET": systemd.path, "WATCHDOG_USEC": "1000000"}
    log = open(d / "serve.log", "w")
    proc = subprocess.Popen([sys.executable, "-m", "robotnav", "serve", "--config", "config/sim.yaml",
                             "--map", "lab", "--initial-pose", *map(str, START), "--socket", str(sock),
                             "--state-dir", str(d / "state")],
                            cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    s = Served(proc, sock, systemd, d / "state")
    s.log_path = d / "serve.log"
    try:
        systemd.wait_for("READY=1", timeout_s=100)  # imports, numba cache, planner fork, first scans
        yield s
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        log.close()
        systemd.close()


def test_ready_then_watchdog_keeps_arriving_and_the_robot_idles(served):
    n = served.systemd.count("WATCHDOG=1")
    served.systemd.wait_for("WATCHDOG=1", n + 3, timeout_s=30)  # pings at half of WATCHDOG_USEC
    assert oct(os.stat(served.sock).st_mode & 0o777) == "0o660"
    st = served.status()
    assert st["state"] == "idle" and st["goal"] is None and st["pose"]["known"]
    assert abs(st["pose"]["x"] - START[0]) < 0.1 and abs(st["pose"]["y"] - START[1]) < 0.1
    assert set(st["drivers"]) == {"lidar", "imu", "motors"} and st["drivers"]["lidar"]["ok"]
    assert st["loop"]["cycles"] > 0 and st["loop"]["cycle_ms_p99"] >= st["loop"]["cycle_ms_p50"] > 0
    assert any(m.startswith("STATUS=") or "\nSTATUS=" in m for m in served.systemd.messages)


def test_goto_wait_reaches_a_reachable_goal(served):
    r = served.client("goto", *map(str, NEAR_GOAL), "--wait")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "accepted" in r.stdout and "reached" in r.stdout
    st = served.status()
    assert st["state"] == "idle" and st["last_goal"]["outcome"] == "reached"
    assert abs(st["pose"]["x"] - NEAR_GOAL[0]) < 0.1 and abs(st["pose"]["y"] - NEAR_GOAL[1]) < 0.1


def test_a_goal_in_a_wall_or_outside_the_map_is_refused_with_the_reason(served):
    r = served.client("goto", *map(str, IN_WALL))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [r.stderr.strip()] and "obstacle" in r.stderr, r.stderr
    r = served.client("goto", "50", "1")
    assert r.returncode == 2 and "outside the map" in r.stderr and "Traceback" not in r.stderr
    assert served.status()["state"] == "idle"


def _speed(st):
    return (st["speed"]["vx_mps"] ** 2 + st["speed"]["vy_mps"] ** 2) ** 0.5


def test_cancel_stops_a_goal_and_a_waiting_goto_exits_3(served):
    waiting = subprocess.Popen([sys.executable, "-m", "robotnav", "goto", *map(str, FAR_GOAL), "--wait",
                                "--socket", str(served.sock)], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    try:
        served.wait_status(lambda st: st["goal"] is not None and _speed(st) > 0.05,
                           "the robot to drive towards the far goal")
        r = served.client("cancel")
        assert r.returncode == 0 and "cancelled" in r.stdout
        out, err = waiting.communicate(timeout=30)
        assert waiting.returncode == 3, out + err
        assert "cancelled" in out
    finally:
        if waiting.poll() is None:
            waiting.kill()
            waiting.wait()
    st = served.wait_status(lambda st: _speed(st) < 0.02, "the robot to stand still")
    assert st["state"] == "idle" and st["goal"] is None and st["last_goal"]["outcome"] == "cancelled"


def test_estop_latches_until_resume(served):
    assert served.client("estop").returncode == 0
    for _ in range(2):  # latched: still there a moment later, goals refused
        st = served.status()
        assert st["state"] == "e-stop" and st["estop"]
        r = served.client("goto", *map(str, NEAR_GOAL))
        assert r.returncode == 1 and "e-stop" in r.stderr
    r = served.client("resume")
    assert r.returncode == 0 and "cleared" in r.stdout
    assert served.status()["state"] == "idle"
    r = served.client("goto", *map(str, START[:2]), "--json")
    assert r.returncode == 0 and json.loads(r.stdout.splitlines()[0])["ok"]
    assert served.client("cancel").returncode == 0


def _garbage_client(path, payload, close_early):
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(20)
        s.connect(str(path))
        try:
            s.sendall(payload)
        except BrokenPipeError:  # the service hung up on an over-long line: its reply is queued
            pass
        if close_early:
            return None  # gone before any reply (mid-request when the payload has no newline)
        try:
            s.shutdown(socket.SHUT_WR)
        except OSError:
            pass
        chunks = []
        while True:
            b = s.recv(65536)
            if not b:
                return b"".join(chunks)
            chunks.append(b)


def test_a_burst_of_malformed_requests_leaves_it_serving(served):
    bad = [b"garbage\n", b"[1, 2]\n", b'{"cmd": "fly"}\n', b'{"cmd": "goto", "x": "a", "y": 1}\n',
           b'{"cmd": "goto", "x": NaN, "y": 1}\n', b'{"cmd": "wait", "goal_id": 12345}\n',
           b'{"cmd": "mission", "waypoints": [[1]]}\n', b"\xff\xfe\n", b'{"no": "cmd"}\n']
    threads, replies = [], []
    for i in range(12):
        payload = b"".join(bad) * 5
        close_early = i % 3 == 0
        if close_early:
            payload += b'{"cmd": "status"'  # no newline: a request cut off by the disconnect
        t = threading.Thread(target=lambda p=payload, c=close_early: replies.append(_garbage_client(served.sock, p, c)))
        threads.append(t)
        t.start()
    huge = _garbage_client(served.sock, b"x" * 70_000 + b"\n", False)
    for t in threads:
        t.join(timeout=60)
    answered = [r for r in replies if r is not None]
    assert len(answered) == 8
    for r in answered:
        lines = [json.loads(x) for x in r.splitlines()]
        assert len(lines) == 5 * len(bad) and all(not x["ok"] and x["code"] == "bad_request" for x in lines)
    assert b"longer than" in huge
    n = served.systemd.count("WATCHDOG=1")
    assert served.status()["state"] == "idle"
    served.systemd.wait_for("WATCHDOG=1", n + 2, timeout_s=30)
    assert served.proc.poll() is None


def test_sigterm_gives_exit_0_and_stopping(served):
    last = served.status()["pose"]
    served.proc.send_signal(signal.SIGTERM)
    assert served.proc.wait(timeout=60) == 0, served.log_path.read_text()
    served.systemd.wait_for("STOPPING=1", timeout_s=5)
    log = served.log_path.read_text()
    assert "SIGTERM: stopping" in log and "serve ended" in log and "Traceback" not in log
    assert not served.sock.exists()  # the socket file is removed
    saved = json.loads((served.state_dir / "last_pose.json").read_text())
    assert abs(saved["x"] - last["x"]) < 0.05 and abs(saved["y"] - last["y"]) < 0.05  # for the next start
