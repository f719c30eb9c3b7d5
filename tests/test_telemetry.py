"""Recording, replay, the black box and the live view, on short simulated runs."""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

import pytest

from robotnav.core.types import DeviceHealth

ROOT = pathlib.Path(__file__).resolve().parents[1]
SIM_S = 3.0

pytest.importorskip("foxglove")
pytest.importorskip("mcap")


def _mission(sim_s: float = SIM_S, scenario: str = "lab_dynamic"):
    from robotnav.config import load_config
    from robotnav.runtime.sim_harness import Mission
    from robotnav.sim.scenario import load_scenario

    cfg = load_config(ROOT / "config" / "sim.yaml")
    sc = load_scenario(ROOT / "config" / "scenarios" / f"{scenario}.yaml", cfg.geometry.footprint_radius_m,
                       unknown_is_occupied=cfg.map.unknown_is_occupied)
    sc = dataclasses.replace(sc, time_limit_s=sim_s)
    return cfg, sc, Mission(cfg, sc)


def _record(tmp_path: pathlib.Path, wrap_lidar=None, **opts):
    from robotnav.telemetry.options import TelemetryOptions
    from robotnav.telemetry.simrun import sim_telemetry

    cfg, sc, m = _mission()
    out = tmp_path / "run.mcap"
    factory, tel = sim_telemetry(TelemetryOptions(record=out, lossless=True, **opts), m, sc, "hybrid")
    if wrap_lidar is not None:
        inner = factory

        def factory(ctx):  # noqa: F811
            return inner(dataclasses.replace(ctx, lidar=wrap_lidar(ctx.lidar, ctx.clock)))
    try:
        result = m.run(factory, mode="hybrid")
    finally:
        tel.close()
    return out, result, tel, m


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    return _record(tmp_path_factory.mktemp("rec"))


def _summary(path: pathlib.Path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    assert s is not None and s.statistics is not None
    counts = {}
    schemas = {}
    for cid, ch in s.channels.items():
        counts[ch.topic] = s.statistics.channel_message_counts.get(cid, 0)
        schemas[ch.topic] = s.schemas[ch.schema_id].name
    return counts, schemas


def test_recording_has_every_channel_with_its_schema_and_rate(recorded):
    path, result, tel, m = recorded
    counts, schemas = _summary(path)
    expected = {"/scan": "foxglove.LaserScan", "/tf": "foxglove.FrameTransforms", "/pose": "foxglove.PoseInFrame",
                "/plan": "foxglove.PosesInFrame", "/local_goal": "foxglove.PoseInFrame",
                "/dwa": "foxglove.SceneUpdate", "/tracks": "foxglove.SceneUpdate", "/costmap": "foxglove.Grid",
                "/map": "foxglove.Grid", "/log": "foxglove.Log", "/truth/pose": "foxglove.PoseInFrame",
                "/truth/obstacles": "foxglove.SceneUpdate", "/imu": "robotnav.Imu", "/wheels": "robotnav.Wheels",
                "/cmd_vel": "robotnav.CmdVel", "/safety": "robotnav.Safety",
                "/diagnostics": "robotnav.Diagnostics", "/pose/covariance": "robotnav.PoseCovariance",
                "/robotnav/cycle": "robotnav.Cycle", "/robotnav/meta": "robotnav.Meta"}
    for topic, schema in expected.items():
        assert schemas.get(topic) == schema, topic
        assert counts[topic] > 0, topic
    cycles = result["control_cycles"]
    assert cycles >= 50  # 3 s at 20 Hz
    for topic in ("/pose", "/tf", "/cmd_vel", "/robotnav/cycle", "/truth/pose", "/diagnostics"):
        assert counts[topic] == cycles, topic
    # the simulated lidar turns at 10 Hz: a scan every other cycle
    assert abs(counts["/scan"] - SIM_S * 10) <= 2
    assert counts["/imu"] >= 4 * cycles  # the IMU samples faster than the loop
    assert counts["/costmap"] <= SIM_S + 2  # the costmap at 1 Hz
    assert tel.dropped == 0


def test_replay_reproduces_the_recorded_poses_and_is_deterministic(recorded):
    from robotnav.telemetry.replay import replay

    path, result, _tel, _m = recorded
    a = replay(path)
    b = replay(path)
    assert a["cycles"] == result["control_cycles"]
    assert a["pose_diff_m_max"] <= 1e-3
    assert a["cmd_diff_max"] <= 1e-9 and a["status_mismatches"] == 0
    a.pop("wall_s"), b.pop("wall_s")
    assert a == b


def test_replay_with_another_config_shows_the_change(recorded, tmp_path):
    import yaml

    from robotnav.telemetry.replay import replay

    path = recorded[0]
    cfg = yaml.safe_load((ROOT / "config" / "sim.yaml").read_text())
    cfg["limits"]["max_vx_mps"] = 0.2  # slower: the commands change, the estimate follows the sensors
    alt = tmp_path / "slow.yaml"
    alt.write_text(yaml.safe_dump(cfg))
    res = replay(path, config=str(alt))
    assert res["cmd_diff_max"] > 0.05
    assert res["first_divergence_t_s"] is not None


def test_replay_record_and_report_trace(recorded, tmp_path):
    from robotnav.telemetry.replay import replay
    from robotnav.telemetry.trace import trace_from_mcap

    path, result, _tel, _m = recorded
    out = tmp_path / "again.mcap"
    replay(path, record=out)
    assert replay(out)["pose_diff_m_max"] <= 1e-3  # a replay's recording replays too
    tr = trace_from_mcap(path)
    n = result["control_cycles"]
    assert tr.estimate.shape == (n, 4) and tr.truth.shape == (n, 4) and tr.speed_mps.shape == (n,)
    assert tr.grid is not None and tr.start == (1.0, 1.0, 0.0)
    assert tr.goal is not None and len(tr.plans) >= 1 and tr.plans[0][1].shape[1] == 2
    assert len(tr.people) >= 1 and all(p.shape[1] == 3 for p in tr.people)
    assert tr.scans and tr.scans[0][1].shape[1] == 2 and tr.dwa
    assert abs(tr.truth[-1, 1] - tr.estimate[-1, 1]) < 0.2  # the estimate follows the truth


class _FailingLidar:
    """The simulated lidar, reported failed from ``t_fail`` on (an injected fault)."""

    def __init__(self, inner, clock, t_fail: float, crash: bool = False) -> None:
        self.inner, self.clock, self.t_fail, self.crash = inner, clock, t_fail, crash

    def health(self):
        if self.clock.now() >= self.t_fail:
            return DeviceHealth(False, True, 9.0, "injected fault")
        return self.inner.health()

    def latest_scan(self):
        if self.crash and self.clock.now() >= self.t_fail:
            raise RuntimeError("injected crash")
        return self.inner.latest_scan()

    def __getattr__(self, name):
        return getattr(self.inner, name)


def _blackbox_files(d: pathlib.Path):
    return sorted(d.glob("blackbox-*.mcap"))


def _meta(path: pathlib.Path) -> dict:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        for _s, _c, msg in make_reader(f).iter_messages(topics=["/robotnav/meta"]):
            return json.loads(msg.data)
    raise AssertionError("no meta")


def test_black_box_is_written_on_an_injected_fault(tmp_path):
    bb = tmp_path / "bb"
    _path, _res, tel, _m = _record(tmp_path, wrap_lidar=lambda lidar, c: _FailingLidar(lidar, c, 2.0), blackbox_dir=bb)
    files = _blackbox_files(bb)
    assert len(files) == 1, tel.stats()
    meta = _meta(files[0])
    assert "injected fault" in meta["blackbox_reason"]
    counts, _ = _summary(files[0])
    assert counts["/robotnav/cycle"] >= 30 and counts["/scan"] > 0  # the run up to the stop
    from robotnav.telemetry.replay import replay

    res = replay(files[0])  # a black box replays, from its first recorded estimate
    assert res["segment"] and res["cycles"] >= 29 and res["pose_diff_m_max"] < 0.05


def test_black_box_is_written_on_a_crash_and_nothing_without_a_cause(tmp_path):
    bb = tmp_path / "bb"
    with pytest.raises(RuntimeError, match="injected crash"):
        _record(tmp_path, wrap_lidar=lambda lidar, c: _FailingLidar(lidar, c, 1.0, crash=True), blackbox_dir=bb)
    files = _blackbox_files(bb)
    assert len(files) == 1 and "crash" in _meta(files[0])["blackbox_reason"]
    quiet = tmp_path / "quiet"
    _record(tmp_path / "q", blackbox_dir=quiet)
    assert _blackbox_files(quiet) == []


def test_black_box_ring_is_bounded_in_time_and_bytes(tmp_path):
    from robotnav.telemetry.sinks import BlackBox

    box = BlackBox(tmp_path, seconds=30.0, max_bytes=10_000, keep=3)
    for k in range(10_000):  # 100 s at 100 Hz
        box.add(k * 0.01, "/log", b"x" * 10)
    assert len(box) <= 3001
    for k in range(100):
        box.add(100 + k * 0.01, "/log", b"y" * 1000)
    assert len(box) <= 10


def test_live_view_serves_the_channels_on_loopback(tmp_path):
    from websockets.sync.client import connect

    from robotnav.telemetry.options import TelemetryOptions
    from robotnav.telemetry.simrun import sim_telemetry

    cfg, sc, m = _mission(2.0)
    factory, tel = sim_telemetry(TelemetryOptions(live=("127.0.0.1", 0), lossless=True), m, sc, "hybrid")
    tel.start()
    try:
        assert tel.live is not None
        got: dict = {"advertised": {}, "binary": []}
        subscribed = threading.Event()
        received = threading.Event()
        with connect(f"ws://127.0.0.1:{tel.live.port}", subprotocols=["foxglove.sdk.v1"],
                     open_timeout=30) as ws:
            def reader():
                try:
                    for msg in ws:
                        if isinstance(msg, str):
                            d = json.loads(msg)
                            if d.get("op") == "advertise":
                                for ch in d["channels"]:
                                    got["advertised"][ch["topic"]] = ch
                                if "/pose" in got["advertised"] and not subscribed.is_set():
                                    ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                        {"id": 1, "channelId": got["advertised"]["/pose"]["id"]}]}))
                                    subscribed.set()
                        elif msg[:1] == b"\x01":
                            got["binary"].append(msg)
                            received.set()
                except Exception:
                    pass

            th = threading.Thread(target=reader, daemon=True)
            th.start()
            assert subscribed.wait(30)
            m.run(factory, mode="hybrid")
            assert received.wait(30)
            ws.close()
            th.join(10)
        adv = got["advertised"]
        for topic in ("/scan", "/tf", "/pose", "/plan", "/dwa", "/tracks", "/cmd_vel", "/log", "/map"):
            assert topic in adv, topic
        assert adv["/pose"]["schemaName"] == "foxglove.PoseInFrame"
        assert "/robotnav/cycle" not in adv  # replay data stays in the recording
        assert int.from_bytes(got["binary"][0][1:5], "little") == 1  # our subscription
    finally:
        tel.close()


def test_live_option_binds_loopback_unless_a_host_is_given():
    from robotnav.core.errors import UsageError
    from robotnav.telemetry.options import parse_live

    assert parse_live("8765") == ("127.0.0.1", 8765)
    assert parse_live("0.0.0.0:9000") == ("0.0.0.0", 9000)
    with pytest.raises(UsageError, match="--live"):
        parse_live("host:notaport")


def test_record_dir_rotates_files_and_deletes_the_oldest(tmp_path):
    import os

    from mcap.reader import make_reader

    from robotnav.telemetry.sinks import RecordSink

    sink = RecordSink(None, tmp_path, 0.4, on_open=lambda s: None)  # 400 kB budget: 100 kB files
    payload = os.urandom(4000)  # incompressible
    for k in range(1000):  # 4 MB in all
        sink.log("/robotnav/cycle", payload, k * 0.05)
        sink.after_cycle()
    sink.close()
    kept = sorted(tmp_path.glob("robotnav-*.mcap"))
    assert len(sink.files) >= 10  # rotated
    assert 2 <= len(kept) < len(sink.files)  # the oldest deleted
    assert sum(p.stat().st_size for p in kept) <= 0.4e6 + 200_000  # the budget and the open file
    assert kept[-1] == sink.files[-1]
    counts = []
    for p in kept:  # every kept file is a whole MCAP file
        with open(p, "rb") as f:
            counts.append(sum(1 for _ in make_reader(f).iter_messages()))
    assert all(n > 0 for n in counts[:-1])  # the newest may have just been opened


def test_foxglove_layout_shows_recorded_channels():
    from robotnav.telemetry.channels import SPECS

    layout = json.loads((ROOT / "config" / "foxglove" / "robotnav.json").read_text())
    panels, topics = [], set()

    def walk(node):
        if isinstance(node, dict):
            if node.get("type") == "panel":
                panels.append(node["panelType"])
                cfg = node.get("config") or {}
                topics.update((cfg.get("topics") or {}).keys())
                topics.update(p["value"].split(".")[0] for p in cfg.get("paths") or [])
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(layout)
    assert {"ThreeDee", "Plot", "Log"} <= set(panels)
    assert {"/map", "/scan", "/plan", "/tracks", "/dwa", "/cmd_vel", "/diagnostics"} <= topics
    assert topics <= set(SPECS)  # every topic the layout names is one we record


# the writer process --------------------------------------------------------------------------
linux_only = pytest.mark.skipif(not pathlib.Path("/proc/self/stat").exists(), reason="reads /proc")


def _proc_state(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of a live process, None when it is gone (a zombie counts as gone)."""
    try:
        fields = pathlib.Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return None if fields[0] in ("Z", "X") else (fields[0], int(fields[1]))


def _writer_children() -> list[int]:
    """This process's telemetry writer children that are still running."""
    out = []
    for d in pathlib.Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        st = _proc_state(int(d.name))
        try:
            cmd = (d / "cmdline").read_bytes()
        except OSError:
            continue
        if st is not None and st[1] == os.getpid() and b"robotnav.telemetry.writer" in cmd:
            out.append(int(d.name))
    return out


@linux_only
def test_the_writer_process_ignores_a_group_stop_and_ends_with_close(tmp_path):
    from robotnav.telemetry.options import TelemetryOptions
    from robotnav.telemetry.recorder import Telemetry

    tel = Telemetry(TelemetryOptions(blackbox_dir=tmp_path), meta={}, now=lambda: 0.0).start()
    pid = tel.writer_pid
    assert pid is not None and pid in _writer_children()
    for sig in (signal.SIGTERM, signal.SIGINT):  # a stop sent to the process group: the parent decides
        os.kill(pid, sig)
    time.sleep(0.3)
    assert _proc_state(pid) is not None
    tel.close()
    assert _proc_state(pid) is None and _writer_children() == []
    st = tel.stats()
    assert st["writer_failures"] == 0 and st["messages"] >= 1  # it finished in order, with its stats


_KILLED_PARENT = """
import logging, os, pathlib, signal, sys, time
from robotnav.telemetry.options import TelemetryOptions
from robotnav.telemetry.recorder import Telemetry
d = pathlib.Path(sys.argv[1])
tel = Telemetry(TelemetryOptions(record=d / "run.mcap", blackbox_dir=d / "bb"), meta={}, now=time.monotonic)
tel.start()
logging.getLogger("robotnav.test").warning("the last words")
print(tel.writer_pid, flush=True)
time.sleep(0.2)
os.kill(os.getpid(), signal.SIGKILL)
"""


@linux_only
def test_a_killed_robot_process_leaves_a_black_box_a_closed_recording_and_no_writer(tmp_path):
    from mcap.reader import make_reader

    from robotnav.telemetry.writer import PARENT_GONE

    p = subprocess.run([sys.executable, "-c", _KILLED_PARENT, str(tmp_path)], capture_output=True, text=True,
                       timeout=120, cwd=ROOT)
    assert p.returncode == -signal.SIGKILL, p.stderr
    pid = int(p.stdout.split()[0])
    deadline = time.monotonic() + 30.0
    while _proc_state(pid) is not None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _proc_state(pid) is None  # the writer did not outlive its work
    files = _blackbox_files(tmp_path / "bb")
    assert len(files) == 1 and _meta(files[0])["blackbox_reason"] == PARENT_GONE
    with open(files[0], "rb") as f:
        logs = [m.data for _s, _c, m in make_reader(f).iter_messages(topics=["/log"])]
    assert any(b"the last words" in d for d in logs)
    counts, _ = _summary(tmp_path / "run.mcap")  # closed: its summary was written
    assert counts["/log"] >= 2


class _WriterKiller:
    """The simulated lidar, which kills this process's telemetry writer once, at ``t_kill``."""

    def __init__(self, inner, clock, t_kill: float) -> None:
        self.inner, self.clock, self.t_kill, self.killed = inner, clock, t_kill, []

    def latest_scan(self):
        if not self.killed and self.clock.now() >= self.t_kill:
            self.killed = _writer_children()
            for pid in self.killed:
                os.kill(pid, signal.SIGKILL)
        return self.inner.latest_scan()

    def __getattr__(self, name):
        return getattr(self.inner, name)


@linux_only
def test_a_writer_that_dies_is_replaced_and_the_run_goes_on(tmp_path):
    killers = []

    def wrap(lidar, clock):
        killers.append(_WriterKiller(lidar, clock, 1.0))
        return killers[-1]

    _out, _res, tel, m = _record(tmp_path, wrap_lidar=wrap)
    assert len(killers[0].killed) == 1
    st = tel.stats()
    assert st["writer_failures"] == 1 and st["errors"] >= 1
    assert m.loop.cycle_s.total >= SIM_S * 20 - 2  # the loop went on
    counts, _ = _summary(tmp_path / "run-restart1.mcap")  # the new writer's file, closed
    assert counts["/robotnav/cycle"] >= (SIM_S - 1.0) * 20 - 10
    assert _writer_children() == []


def test_costmap_channel_is_the_local_layer_where_it_lies():
    import numpy as np

    from robotnav.core.types import Pose2D
    from robotnav.perception.local_layer import LocalLayer
    from robotnav.perception.params import PerceptionParams
    from robotnav.telemetry.recorder import _local_layer

    layer = LocalLayer(PerceptionParams(), Pose2D(1.0, -2.0, 0.3))
    pt = np.array([[4.32, 1.17]])
    layer.update(0.0, pt, np.array([True]), np.array([3.0, 1.0]), 0.01)

    class _Perception:
        pass

    per = _Perception()
    per.layer = layer
    occ, res, origin = _local_layer(per)
    assert occ.shape == (layer.n, layer.n) and res == layer.resolution
    iy, ix = np.nonzero(occ)
    centres = origin.transform_points(np.column_stack([(ix + 0.5) * res, (iy + 0.5) * res]))
    assert len(centres) == 1 and np.hypot(*(centres[0] - pt[0])) <= res * 0.75


@linux_only
def test_a_start_up_cut_short_leaves_no_writer_and_no_traceback(tmp_path, monkeypatch):
    import socket

    from robotnav.telemetry.options import TelemetryOptions
    from robotnav.telemetry.writer import WriterProcess, writer_init

    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    with a, b:  # the parent stopped before the whole set-up reached the child
        p = subprocess.run([sys.executable, "-m", "robotnav.telemetry.writer", str(b.fileno()), "1"],
                           input=b"\x80\x05trunc", pass_fds=(b.fileno(),), capture_output=True, timeout=60, cwd=ROOT)
    assert p.returncode == 1 and b"Traceback" not in p.stderr, p.stderr

    def stopped(self, timeout):  # a stop signal arrives while the parent waits for "ready"
        raise KeyboardInterrupt

    monkeypatch.setattr(WriterProcess, "receive", stopped)
    w = WriterProcess(writer_init(TelemetryOptions(blackbox_dir=tmp_path), {}, None, False))
    with pytest.raises(KeyboardInterrupt):
        w.start()
    assert _writer_children() == [] and w.link is None


def test_killing_a_writer_the_kernel_has_not_reaped_does_not_raise_into_the_loop():
    # the recorder replaces a dead writer from the control thread: a wait that times out must not
    # escape from its exception handler and stop the loop
    from robotnav.telemetry.writer import WriterProcess

    class Unreaped:
        pid = 12345
        killed = False

        def kill(self):
            self.killed = True

        def wait(self, timeout=None):
            raise subprocess.TimeoutExpired("writer", timeout)

        def poll(self):
            return None

    w = WriterProcess({})
    w.proc = Unreaped()
    w.kill()
    assert w.proc.killed
