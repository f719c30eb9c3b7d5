"""The service's parts in-process: sd_notify, the goal checks, the socket server's robustness, the
client commands' imports, and the watchdog's silence when the lidar goes stale (the simulated robot
on a simulated clock, so no wall-clock waits)."""

import concurrent.futures
import json
import os
import socket
import subprocess
import sys
import threading

import numpy as np
import pytest

from robotnav.core.errors import GoalOccupied, NoPath, OutsideMap
from robotnav.maps.grid import OccupancyGrid
from robotnav.runtime import protocol
from robotnav.runtime.goal_check import GoalCheck
from robotnav.runtime.notify import Notifier
from robotnav.runtime.socket_server import GoalBook, RequestServer

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


# sd_notify ---------------------------------------------------------------------------------------
def _dgram(path):
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(str(path))
    s.settimeout(5)
    return s


def test_notifier_speaks_the_notify_socket_protocol(tmp_path):
    sd = _dgram(tmp_path / "n.sock")
    n = Notifier.from_environ({"NOTIFY_SOCKET": str(tmp_path / "n.sock"), "WATCHDOG_USEC": "3000000"})
    assert n.enabled and n.watchdog_interval_s == pytest.approx(1.5)
    assert n.ready("idle, at (1.00, 1.00)")
    assert sd.recv(4096) == b"READY=1\nSTATUS=idle, at (1.00, 1.00)"
    n.watchdog()
    assert sd.recv(4096) == b"WATCHDOG=1"
    assert n.status("a\nb") and not n.status("a\nb")  # one line; sent only when it changes
    assert sd.recv(4096) == b"STATUS=a b"
    n.stopping()
    assert sd.recv(4096) == b"STOPPING=1"
    n.close()
    sd.close()


def test_notifier_abstract_address_and_silence_outside_systemd(tmp_path):
    name = f"robotnav-test-{os.getpid()}"
    sd = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sd.bind("\0" + name)
    sd.settimeout(5)
    n = Notifier.from_environ({"NOTIFY_SOCKET": "@" + name})
    assert n.watchdog_interval_s is None
    assert n.ready() and sd.recv(4096) == b"READY=1"
    sd.close()
    assert not n.send(WATCHDOG=1)  # the manager went away: a warning, never an exception
    off = Notifier.from_environ({})
    assert not off.enabled and not off.ready()
    other = Notifier.from_environ({"NOTIFY_SOCKET": "@x", "WATCHDOG_USEC": "1000000", "WATCHDOG_PID": "1"})
    assert other.watchdog_interval_s is None  # the watchdog is meant for another process


# goal checks -------------------------------------------------------------------------------------
def _room_with_a_closed_box():
    occ = np.zeros((60, 60), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[30:50, 30] = occ[30:50, 50] = occ[30, 30:51] = occ[50, 30:51] = True  # a sealed 1 m box
    return OccupancyGrid(occ, 0.05)


def test_goal_check_names_outside_obstacle_and_unreachable():
    gc = GoalCheck(_room_with_a_closed_box(), 0.2)
    robot = (0.6, 0.6)
    gc.check_goal((1.0, 0.6), robot)  # free and connected
    with pytest.raises(OutsideMap, match="outside the map"):
        gc.check_goal((5.0, 1.0), robot)
    with pytest.raises(GoalOccupied, match="inflated obstacle"):
        gc.check_goal((1.52, 2.0), robot)  # on the box's wall
    with pytest.raises(NoPath, match="not reachable"):
        gc.check_goal((2.0, 2.0), robot)  # inside the sealed box
    with pytest.raises(OutsideMap):
        gc.check_pose((-1.0, 0.5))


# the socket server ---------------------------------------------------------------------------------
class FakeLoop:
    """Completes the service's futures from its own thread, as the control loop would."""

    def __init__(self, answer):
        self.answer = answer
        self.queue = []
        self.cond = threading.Condition()
        self.stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def submit(self, req):
        fut = concurrent.futures.Future()
        with self.cond:
            self.queue.append((req, fut))
            self.cond.notify()
        return fut

    def _run(self):
        while True:
            with self.cond:
                self.cond.wait_for(lambda: self.queue or self.stop)
                if self.stop:
                    return
                req, fut = self.queue.pop(0)
            if fut.set_running_or_notify_cancel():
                fut.set_result(self.answer(req))

    def close(self):
        with self.cond:
            self.stop = True
            self.cond.notify()
        self.thread.join()


@pytest.fixture
def server(tmp_path):
    book = GoalBook()
    loop = FakeLoop(lambda req: {"ok": True, "echo": req["cmd"]})
    srv = RequestServer(tmp_path / "s.sock", loop.submit, book, max_clients=4)
    srv.start()
    yield srv
    srv.close()
    loop.close()


def _lines(path, payload, n):
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
        s.settimeout(10)
        s.connect(str(path))
        s.sendall(payload)
        f = s.makefile("rb")
        return [json.loads(f.readline()) for _ in range(n)]


def test_server_answers_errors_and_keeps_serving(server):
    got = _lines(server.path, b'nonsense\n{"cmd": "dance"}\n\n{"cmd": "status", "id": 7}\n'
                 b'{"cmd": "wait", "goal_id": 3}\n{"cmd": "wait", "goal_id": true}\n', 5)
    assert [g["ok"] for g in got] == [False, False, True, False, False]
    assert got[0]["code"] == "bad_request" and "not JSON" in got[0]["error"]
    assert "unknown command 'dance'" in got[1]["error"]
    assert got[2] == {"ok": True, "echo": "status", "id": 7}
    assert "no goal 3" in got[3]["error"]
    for _ in range(3):  # clients that hang up mid-request leave no trace
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:
            s.connect(str(server.path))
            s.sendall(b'{"cmd": "sta')
    assert _lines(server.path, b'{"cmd": "status"}\n', 1)[0]["ok"]
    assert oct(os.stat(server.path).st_mode & 0o777) == "0o660"


def test_server_serves_clients_at_once_and_bounds_them(server):
    held = [socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) for _ in range(4)]
    try:
        for s in held:
            s.connect(str(server.path))
            s.sendall(b'{"cmd": "status"}\n')
            assert json.loads(s.makefile("rb").readline())["ok"]  # all four open at once
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as s:  # a fifth: told so, then closed
            s.settimeout(10)
            s.connect(str(server.path))
            over = json.loads(s.makefile("rb").readline())
        assert over["code"] == "busy" and "too many clients" in over["error"]
    finally:
        for s in held:
            s.close()


def test_wait_returns_the_outcome_and_a_second_service_is_refused(server, tmp_path):
    from robotnav.navigation.navigator import Goal

    task = server.book.start((Goal(1.0, 2.0),), False)
    result = []
    t = threading.Thread(target=lambda: result.extend(
        _lines(server.path, f'{{"cmd": "wait", "goal_id": {task.id}}}\n'.encode(), 1)))
    t.start()
    server.book.end(task, "reached", "")
    t.join(timeout=10)
    assert result[0]["goal"]["outcome"] == "reached" and result[0]["goal"]["id"] == task.id
    from robotnav.core.errors import UsageError

    with pytest.raises(UsageError, match="another service answers"):
        RequestServer(server.path, lambda r: None, GoalBook()).start()


# the client commands ---------------------------------------------------------------------------------
CLIENT = r"""
import argparse, sys
from robotnav.commands import cancel, estop, goto, mission, pose, resume, status
p = argparse.ArgumentParser()
sub = p.add_subparsers()
for m in (cancel, estop, goto, mission, pose, resume, status):
    m.add_parser(sub).set_defaults(run=m.run)
sock = sys.argv[1]
for argv in (["status"], ["goto", "1", "2"], ["goto", "1", "2", "0.5", "--wait"], ["cancel"], ["estop"],
             ["resume"], ["pose", "1", "1", "0"], ["mission", "lab_patrol"], ["status", "--json"]):
    args = p.parse_args(argv + ["--socket", sock])
    assert args.run(args) == 0, argv
heavy = sorted(m for m in sys.modules if m.split(".")[0] in ("numpy", "scipy", "numba"))
print("HEAVY", heavy)
"""


STATUS = {"state": "idle", "pose": {"x": 1.0, "y": 1.0, "yaw": 0.0, "known": True},
          "covariance_xy_yaw": [[1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 1e-4]],
          "localization": {"healthy": True, "reason": ""}, "goal": None, "last_goal": None,
          "speed": {"vx_mps": 0.0, "vy_mps": 0.0, "wz_radps": 0.0},
          "drivers": {"lidar": {"ok": True, "status": "ok"}}, "safety": {"cause": "", "stops": {}},
          "loop": {"rate_hz": 20.0, "cycles": 5, "overruns": 0, "cycle_ms_p50": 1.0, "cycle_ms_p99": 2.0},
          "estop": False, "uptime_s": 3.0}


def test_client_commands_import_neither_numpy_nor_scipy(tmp_path):
    book = GoalBook()

    def answer(req):
        if req["cmd"] in ("goto", "mission"):
            from robotnav.navigation.navigator import Goal

            task = book.start((Goal(1.0, 2.0),), False)
            book.end(task, "reached", "")
            return {"ok": True, "goal": task.as_dict()}
        return {"ok": True, "status": STATUS, "cancelled": None, "pose": {"x": 1, "y": 1, "yaw": 0},
                "was_latched": True}

    loop = FakeLoop(answer)
    srv = RequestServer(tmp_path / "s.sock", loop.submit, book)
    srv.start()
    try:
        r = subprocess.run([sys.executable, "-c", CLIENT, str(srv.path)], cwd=tmp_path, capture_output=True,
                           text=True, timeout=60)
    finally:
        srv.close()
        loop.close()
    assert r.returncode == 0, r.stderr
    assert "(1, 2) reached" in r.stdout and "state:     idle" in r.stdout
    assert "HEAVY []" in r.stdout


def test_client_without_a_service_is_one_line_exit_1(tmp_path):
    r = subprocess.run([sys.executable, "-c", "import sys; from robotnav.commands import status, _client\n"
                        "import argparse; a = argparse.Namespace(socket=sys.argv[1], json=False, watch=False)\n"
                        "try:\n    status.run(a)\nexcept _client.ServiceRefused as e:\n"
                        "    print(e.exit_status, e)", str(tmp_path / "none.sock")],
                       capture_output=True, text=True, timeout=60)
    assert r.stdout.startswith("1 no service on ") and "robotnav serve" in r.stdout


def test_default_socket_path_follows_systemd_then_xdg_then_tmp():
    assert str(protocol.default_socket_path({"RUNTIME_DIRECTORY": "/run/robotnav"})) == "/run/robotnav/robotnav.sock"
    assert str(protocol.default_socket_path({"XDG_RUNTIME_DIR": "/run/user/5"})) == "/run/user/5/robotnav.sock"
    assert str(protocol.default_socket_path({})) == f"/tmp/robotnav-{os.getuid()}/robotnav.sock"


# the watchdog -------------------------------------------------------------------------------------
class RecordingNotifier(Notifier):
    def __init__(self):
        super().__init__("recorder", watchdog_s=0.5)
        self.sent = []

    def send(self, **fields):
        self.sent.append(fields)
        return True

    def take(self, key):
        n = sum(key in f for f in self.sent)
        self.sent.clear()
        return n


@pytest.fixture(scope="module")
def sim_service():
    from robotnav.config import load_config
    from robotnav.core.clock import SimClock
    from robotnav.core.types import Pose2D
    from robotnav.maps.io import load_map
    from robotnav.planning import inflation_radius_m
    from robotnav.runtime.service import Service
    from robotnav.runtime.stack import MissionPlan
    from robotnav.runtime.wiring import build_drivers, build_stack
    from robotnav.sim.realtime import WorldClock
    from robotnav.sim.world import RobotSpec, World

    cfg = load_config(ROOT / "config/sim.yaml")
    grid = load_map(ROOT / "config/maps/lab.yaml")
    start = Pose2D(1.0, 1.0, 0.0)
    world = World(grid, RobotSpec.from_config(cfg), start, params=cfg.sim, rng=np.random.default_rng(0), t0=0.0)
    clock = WorldClock(world, SimClock())
    drivers = build_drivers(cfg, clock, world=world, seed=0)
    stack = build_stack(cfg, grid, drivers, initial_pose=start, t0=clock.now(), mission=MissionPlan(()),
                        deterministic=True)
    drivers.open_all()
    stack.cancel()
    notifier = RecordingNotifier()
    svc = Service(stack=stack, clock=clock, rate_hz=cfg.loop.rate_hz, goal_check=GoalCheck(grid, inflation_radius_m(cfg)),
                  notifier=notifier, map_path="lab", pose_known=True)
    yield svc, drivers, notifier
    stack.navigator.close()
    drivers.close_all()


def test_watchdog_pings_only_while_the_lidar_is_fresh(sim_service):
    svc, drivers, notifier = sim_service
    svc.loop.run(max_cycles=60)  # 3 s of simulated time
    assert svc.ready and any(f.get("READY") == 1 for f in notifier.sent)
    assert notifier.take("WATCHDOG") >= 5  # every 0.25 s (half of WatchdogSec)
    drivers.lidar.close()  # the lidar goes silent
    svc.loop.run(max_cycles=20)  # 1 s: past its 0.5 s staleness limit
    notifier.sent.clear()
    svc.loop.run(max_cycles=60)
    statuses = [f["STATUS"] for f in notifier.sent if "STATUS" in f]
    assert notifier.take("WATCHDOG") == 0  # systemd's watchdog will restart a robot with a dead lidar
    assert statuses and all("lidar" in s for s in statuses)
    assert svc.status(svc.clock.now())["state"] == "fault"
    drivers.lidar.open()  # back: pings resume
    svc.loop.run(max_cycles=40)
    assert notifier.take("WATCHDOG") >= 3
    assert svc.status(svc.clock.now())["state"] == "idle"


def test_requests_are_answered_between_cycles(sim_service):
    svc, _drivers, _notifier = sim_service
    futs = [svc.submit({"cmd": "goto", "x": 1.5, "y": 1.0}), svc.submit({"cmd": "status"}),
            svc.submit({"cmd": "goto", "x": 4.0, "y": 6.0}), svc.submit({"cmd": "estop"}),
            svc.submit({"cmd": "goto", "x": 1.5, "y": 1.0}), svc.submit({"cmd": "resume"}),
            svc.submit({"cmd": "pose", "x": 50, "y": 1, "yaw": 0})]
    assert not any(f.done() for f in futs)  # nothing touches the stack outside the loop
    svc.loop.run(max_cycles=1)
    r = [f.result(timeout=0) for f in futs]
    assert r[0]["ok"] and r[0]["goal"]["id"] >= 1
    assert r[1]["status"]["goal"]["id"] == r[0]["goal"]["id"]
    assert r[2]["code"] == "occupied"
    assert r[3]["ok"] and svc.book.last_ended().outcome == "cancelled"  # the e-stop ended goal 1
    assert r[4]["code"] == "estop" and r[5]["was_latched"]
    assert r[6]["code"] == "outside_map"


# Ctrl-C ------------------------------------------------------------------------------------------
def _echo_plan(grid, start, goal, dyn):
    return ("planned", tuple(goal))


def test_ctrl_c_does_not_kill_the_planner_child(capfd):
    import signal
    import time

    from robotnav.navigation.plan_process import ProcessPlanWorker, fork_available

    if not fork_available():
        pytest.skip("no fork on this platform")
    grid = OccupancyGrid(np.zeros((4, 4), dtype=bool), 0.1)
    w = ProcessPlanWorker(False, 0.0, _echo_plan)

    def plan(goal):
        assert w.submit_plan(0.0, grid, (0.1, 0.1), goal, ())
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            got = w.poll(0.0)
            if got is not None:
                return got[0]
            time.sleep(0.01)
        raise AssertionError("no answer from the planner child")

    try:
        assert plan((0.3, 0.3)) == ("planned", (0.3, 0.3))  # the child is in its loop
        os.kill(w._proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C sends the process group
        assert plan((0.2, 0.2)) == ("planned", (0.2, 0.2))  # still there, same process
    finally:
        w.close()
    assert "KeyboardInterrupt" not in capfd.readouterr().err


def test_missions_are_checked_waypoint_by_waypoint(sim_service):
    svc, _drivers, _notifier = sim_service
    futs = [svc.submit({"cmd": "mission", "waypoints": [[1.5, 1.0], [1.0, 1.5, 0.5]], "loop": True, "map": "lab"}),
            svc.submit({"cmd": "status"}),
            svc.submit({"cmd": "mission", "waypoints": [[1.5, 1.0], [4.0, 6.0]]}),
            svc.submit({"cmd": "mission", "waypoints": [[1.5, 1.0]], "map": "/elsewhere/other.yaml"}),
            svc.submit({"cmd": "mission", "waypoints": []}),
            svc.submit({"cmd": "cancel"})]
    svc.loop.run(max_cycles=1)
    r = [f.result(timeout=0) for f in futs]
    assert r[0]["ok"] and r[0]["goal"]["loop"] and len(r[0]["goal"]["waypoints"]) == 2
    g = r[1]["status"]["goal"]
    assert g["id"] == r[0]["goal"]["id"] and g["waypoints"] == 2 and g["loop"]
    assert r[2]["code"] == "occupied" and "waypoint 2" in r[2]["error"]
    assert r[3]["code"] == "bad_request" and "/elsewhere/other.yaml" in r[3]["error"]
    assert r[4]["code"] == "bad_request"
    assert r[5]["cancelled"] == r[0]["goal"]["id"]


def test_an_unknown_pose_refuses_goals_until_it_is_set(sim_service):
    svc, _drivers, _notifier = sim_service
    svc.pose_known = False  # as after a start without --initial-pose and no saved pose
    futs = [svc.submit({"cmd": "goto", "x": 1.5, "y": 1.0}), svc.submit({"cmd": "status"}),
            svc.submit({"cmd": "pose", "x": 4.0, "y": 6.0, "yaw": 0.0}),  # in the wall
            svc.submit({"cmd": "pose", "x": 1.0, "y": 1.0, "yaw": 0.0}),
            svc.submit({"cmd": "goto", "x": 1.5, "y": 1.0}), svc.submit({"cmd": "cancel"})]
    svc.loop.run(max_cycles=1)
    r = [f.result(timeout=0) for f in futs]
    assert r[0]["code"] == "pose_unknown" and "robotnav pose" in r[0]["error"]
    assert r[1]["status"]["pose"]["known"] is False
    assert r[2]["code"] == "occupied"
    assert r[3]["ok"] and svc.pose_known
    assert r[4]["ok"] and r[5]["cancelled"] == r[4]["goal"]["id"]


def test_status_watch_repeats_until_ctrl_c(tmp_path):
    import signal

    loop = FakeLoop(lambda req: {"ok": True, "status": STATUS})
    srv = RequestServer(tmp_path / "s.sock", loop.submit, GoalBook())
    srv.start()
    p = subprocess.Popen([sys.executable, "-c", "import sys; from robotnav.cli import main; sys.exit(main(sys.argv[1:]))",
                          "status", "--watch", "--interval", "0.1", "--json", "--socket", str(srv.path)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         # Ctrl-C as a terminal delivers it: a suite run in the background of a
                         # shell inherits SIGINT ignored, and so would this child (seen as a hang)
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        lines = [json.loads(p.stdout.readline()) for _ in range(3)]  # it keeps asking
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=30)  # what it printed meanwhile is read: no full pipe
        assert p.returncode == 0, err
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        srv.close()
        loop.close()
    assert all(x["state"] == "idle" for x in lines)
