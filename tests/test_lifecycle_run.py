"""`robotnav run` as a process on the emulators: every stop signal, during start-up and while
driving, stops the motors (a STOP frame on the MCU emulator's link), exits 0 and leaves no process
behind; a SIGKILL leaves no planner child; a slow loop exits at once; a second opener of a port
(a probe on run's motor port, a probe on another probe's lidar) is refused naming the holder.

The run's lidar is the RPLidar emulator, its motor controller the MCU emulator (both in this test
process, on ptys), its IMU the mock. Each test waits for the state it wants by an event (a log
line, a frame the emulator received), never by a fixed sleep, with generous bounds. The figures
(signal → exit, signal → STOP frame) are printed; run with ``-s`` to see them.
"""

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from drivers.lidar.emulator import RPLidarEmulator
from drivers.motors.emulator import SerialEmulator
from tests.helpers import wait_for

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1"}
START_BOUND_S = 120.0  # start-up on a loaded machine (imports, numba cache, drivers)
EXIT_BOUND_S = 15.0  # generous bound for the exit; the measured figure is printed
GOAL = ["--map", "config/maps/lab.yaml", "--goal", "6", "1.5", "--initial-pose", "1", "1", "0"]


@pytest.fixture(scope="module")
def lab_view():
    """What the lidar sees from the initial pose (1, 1, 0) in the lab map: the stack localises
    and drives (the view does not follow the robot; a few seconds of driving are all we need)."""
    import numpy as np

    from robotnav.maps.io import load_map
    from robotnav.sim.raycast import RayCaster

    caster = RayCaster.from_grid(load_map(ROOT / "config" / "maps" / "lab.yaml"))

    def ranges(directions_rad):
        r = caster.cast((1.0, 1.0), directions_rad, 11.0)
        return np.where(np.isfinite(r), r, np.nan)
    return ranges


@pytest.fixture
def lidar(lab_view):
    with RPLidarEmulator(ranges=lab_view) as emu:
        yield emu


@pytest.fixture
def mcu():
    with SerialEmulator() as emu:
        yield emu


def _config(tmp_path, lidar, mcu, rate_hz=20.0):
    base = (ROOT / "config" / "sim.yaml").read_text().split("\ndrivers:")[0]
    path = tmp_path / "robot.yaml"
    path.write_text(base + f"""
drivers:
  lidar:
    backend: rplidar
    port: {lidar.path}
  imu:
    backend: mock
  motors:
    backend: mcu_serial
    port: {mcu.path}
loop:
  rate_hz: {rate_hz}
""")
    return path


class Run:
    """``robotnav <args>`` in a child process; its stderr is read by a thread into ``lines``."""

    def __init__(self, *args):
        self.p = subprocess.Popen([sys.executable, "-m", "robotnav", *args], cwd=ROOT, env=ENV,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._cv = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.p.stderr:
            with self._cv:
                self.lines.append(line)
                self._cv.notify_all()
        with self._cv:
            self.lines.append(None)
            self._cv.notify_all()

    @property
    def log(self) -> str:
        with self._cv:
            return "".join(x for x in self.lines if x)

    def wait_line(self, marker: str, timeout_s: float = START_BOUND_S) -> None:
        def seen():
            return any(x is None or marker in x for x in self.lines)
        with self._cv:
            self._cv.wait_for(seen, timeout=timeout_s)
            if not any(x is not None and marker in x for x in self.lines):
                raise AssertionError(f"{marker!r} never logged (exit {self.p.poll()}):\n{self.log}")

    def children(self) -> list[int]:
        return _children(self.p.pid)

    def signal_and_wait(self, sig) -> float:
        """Send ``sig``; the seconds until the process has exited."""
        t0 = time.monotonic()
        self.p.send_signal(sig)
        self.p.wait(EXIT_BOUND_S)
        took = time.monotonic() - t0
        self._reader.join(EXIT_BOUND_S)
        return took

    def kill(self):
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(EXIT_BOUND_S)


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] not in ("Z", "X"):
                out.append(int(entry))
    return out


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except FileNotFoundError:
        return True


def _driving(mcu, since: float) -> bool:
    return any(t >= since and any(abs(w) > 0.05 for w in speeds) for t, _, speeds in list(mcu.firmware.applied))


def _first_stop_after(mcu, t0: float) -> float | None:
    after = [t - t0 for t in list(mcu.firmware.stop_times) if t >= t0]
    return min(after) if after else None


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT],
                         ids=lambda s: s.name)
def test_each_stop_signal_while_driving_stops_the_motors_and_exits_0(sig, tmp_path, lidar, mcu):
    run = Run("run", "--config", str(_config(tmp_path, lidar, mcu)), *GOAL)
    try:
        run.wait_line("mission: goal 1/1")
        t_loop = time.monotonic()
        wait_for(lambda: _driving(mcu, t_loop), START_BOUND_S, "a non-zero wheel command")
        kids = run.children()
        assert kids, "the planner child should be running"
        t_sig = time.monotonic()
        took = run.signal_and_wait(sig)
    finally:
        run.kill()
    assert run.p.returncode == 0, run.log
    stop = _first_stop_after(mcu, t_sig)
    assert stop is not None, "no STOP frame reached the MCU after the signal"
    assert f"{sig.name}: stopping" in run.log and f"stopped ({sig.name})" in run.log, run.log
    wait_for(lambda: all(_gone(k) for k in kids), EXIT_BOUND_S, "the planner child to be gone")
    print(f"\n{sig.name} while driving: exit {took:.3f} s after the signal, first STOP frame "
          f"{stop * 1e3:.1f} ms after it")


@pytest.mark.parametrize("sig,moment", [
    (signal.SIGINT, "loading"),  # config, imports, numba, forking the planner
    (signal.SIGTERM, "handshake"),  # the motor MCU is not answering yet
    (signal.SIGHUP, "motors up"),  # the link is up, the lidar is being opened
    (signal.SIGQUIT, "planner forked"),  # the planner child exists; drivers opening or just opened
], ids=lambda v: v.name if isinstance(v, signal.Signals) else v)
def test_each_stop_signal_during_start_up_exits_0(sig, moment, tmp_path, lidar, mcu):
    if moment == "handshake":
        mcu.faults.silent = True  # it hears the HELLOs but does not answer: open keeps retrying
    run = Run("run", "--config", str(_config(tmp_path, lidar, mcu)), *GOAL)
    try:
        run.wait_line("starting (pid")
        if moment == "handshake":
            wait_for(lambda: mcu.firmware.hellos > 0, START_BOUND_S, "a HELLO at the emulator")
        elif moment == "motors up":
            run.wait_line("motor controller answered")
        elif moment == "planner forked":
            wait_for(run.children, START_BOUND_S, "the planner child")
        kids = run.children()
        t_sig = time.monotonic()
        took = run.signal_and_wait(sig)
    finally:
        run.kill()
    assert run.p.returncode == 0, run.log
    assert f"{sig.name}: stopping" in run.log, run.log
    assert "Traceback" not in run.log, run.log
    stop = _first_stop_after(mcu, t_sig)
    if moment == "motors up":
        assert stop is not None, "the link was up: a STOP frame should have reached the MCU"
    wait_for(lambda: all(_gone(k) for k in kids), EXIT_BOUND_S, "no child left")
    print(f"\n{sig.name} during start-up ({moment}): exit {took:.3f} s after the signal"
          + (f", first STOP frame {stop * 1e3:.1f} ms after it" if stop is not None else ", link not up"))


def test_a_slow_loop_exits_at_once(tmp_path):
    # the config's floor is 1 Hz (issue 21); slower loops (0.02 Hz) are covered on ControlLoop itself
    cfg = tmp_path / "slow.yaml"
    cfg.write_text((ROOT / "config" / "sim.yaml").read_text().replace("rate_hz: 20.0", "rate_hz: 1.0"))
    run = Run("run", "--config", str(cfg), *GOAL)
    try:
        run.wait_line("mission: goal 1/1")  # the first cycle ran; the next one is 1 s away
        took = run.signal_and_wait(signal.SIGTERM)
    finally:
        run.kill()
    assert run.p.returncode == 0, run.log
    assert "run ended: stopped" in run.log, run.log
    print(f"\nSIGTERM at loop.rate_hz 1: exit {took:.3f} s after the signal")


def test_a_sigkill_of_run_leaves_no_planner_child(tmp_path, lidar, mcu):
    run = Run("run", "--config", str(_config(tmp_path, lidar, mcu)), *GOAL)
    try:
        run.wait_line("mission: goal 1/1")
        kids = run.children()
        assert kids
        # meanwhile the motor port is run's: a probe on it is refused, naming run
        probe = subprocess.run([sys.executable, "-m", "robotnav", "probe", "motors", "--port", mcu.path],
                               cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=START_BOUND_S)
        assert probe.returncode == 2, probe.stderr
        lines = probe.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(
            f"robotnav: motors: {mcu.path} is in use by process {run.p.pid} ("), probe.stderr
        assert "robotnav run" in lines[0]
        t0 = time.monotonic()
        run.p.kill()
        run.p.wait(EXIT_BOUND_S)
        wait_for(lambda: all(_gone(k) for k in kids), EXIT_BOUND_S, "the planner child to die with run")
        took = time.monotonic() - t0
    finally:
        run.kill()
    print(f"\nSIGKILL of run: planner child gone {took:.3f} s later")


def test_a_second_probe_on_a_lidar_in_use_is_refused_naming_the_holder(lidar):
    first = subprocess.Popen([sys.executable, "-m", "robotnav", "probe", "lidar", "--port", lidar.path,
                              "--scans", "100000"], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                             stderr=subprocess.DEVNULL, text=True)
    try:
        for line in first.stdout:
            if line.startswith("answered:"):
                break
        wait_for(lambda: lidar.scanning is not None, START_BOUND_S, "the first probe to scan")
        second = subprocess.run([sys.executable, "-m", "robotnav", "probe", "lidar", "--port", lidar.path],
                                cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=START_BOUND_S)
        assert second.returncode == 2
        lines = second.stderr.strip().splitlines()
        assert len(lines) == 1, second.stderr
        assert lines[0].startswith(f"robotnav: lidar: {lidar.path} is in use by process {first.pid} (")
        assert "probe lidar" in lines[0]
        first.send_signal(signal.SIGTERM)  # the probe closes the lidar (stops its scan) and exits 0
        first.wait(EXIT_BOUND_S)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait(EXIT_BOUND_S)
    assert first.returncode == 0
    wait_for(lambda: lidar.scanning is None, EXIT_BOUND_S, "the lidar to be stopped")
