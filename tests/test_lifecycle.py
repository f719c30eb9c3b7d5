"""The process lifecycle's parts: the shutdown path (robotnav.runtime.lifecycle), the interruptible
loop sleep, the planner child dying with its parent, device locks, the emulators' and probes'
argument checks, and the MCU handshake on a loaded machine.

Signals go to small child processes (never to pytest itself); every wait is on an event (a line,
a file, a process ending) with a generous bound, so the tests hold on a loaded machine.
"""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from drivers.base import DriverDeps
from drivers.devlock import DeviceBusy, claim_i2c, lock_holder, open_serial
from robotnav.core.clock import MonotonicClock, PacedSimClock
from robotnav.runtime.lifecycle import STOP_SIGNALS, Lifecycle, StopFlag
from robotnav.runtime.loop import ControlLoop
from tests.helpers import wait_for

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(ROOT)}
BOUND_S = 20.0  # generous bound for an event on a loaded machine (not a timing claim)


def _spawn(code: str, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code), *args], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _read_until(p: subprocess.Popen, marker: str, stream: str = "stdout") -> list[str]:
    """Lines of ``stream`` up to and including the first containing ``marker`` (bounded by the
    test timeout; EOF first is a failure with what was read)."""
    lines = []
    f = getattr(p, stream)
    for line in f:
        lines.append(line)
        if marker in line:
            return lines
    raise AssertionError(f"{marker!r} never came; got {lines!r}; stderr {p.stderr.read() if stream != 'stderr' else ''}")


def _gone(pid: int) -> bool:
    """Not running: no such process, or a zombie nobody has reaped yet (re-parented to init)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except FileNotFoundError:
        return True


# --- the shutdown path, in a child process ------------------------------------------------------
LIFECYCLE_CHILD = """
import logging, sys, time
logging.basicConfig(level=logging.INFO)
from robotnav.core.clock import MonotonicClock
from robotnav.runtime.lifecycle import Lifecycle
from robotnav.runtime.loop import ControlLoop

phase = sys.argv[1]

class Body:
    def cycle(self, now, stages):
        print("cycle", flush=True)
        return True

def run():
    with Lifecycle("child", hard_exit_after_s=5.0) as lc:
        lc.closing(lambda: print("closed first-opened", flush=True), "a")
        lc.closing(lambda: print("closed last-opened", flush=True), "b")
        lc.on_stop(lambda: print("motors stopped", flush=True))
        if phase == "start-up":
            print("ready", flush=True)
            time.sleep(60)  # start-up work: numba loading, drivers opening
            return 5
        if phase == "error":
            print("ready", flush=True)
            raise RuntimeError("boom")
        lc.running()
        loop = ControlLoop(MonotonicClock(), Body(), 0.02, stop=lc.stop)  # one cycle per 50 s
        loop.run()
        print("loop ended", flush=True)
        return 0
    return lc.exit_status

sys.exit(run())
"""


@pytest.mark.parametrize("phase", ["start-up", "running"])
@pytest.mark.parametrize("sig", STOP_SIGNALS, ids=lambda s: s.name)
def test_every_stop_signal_stops_the_motors_first_closes_in_reverse_and_exits_0(sig, phase):
    p = _spawn(LIFECYCLE_CHILD, phase)
    _read_until(p, "ready" if phase == "start-up" else "cycle")
    t0 = time.monotonic()
    p.send_signal(sig)
    out, err = p.communicate(timeout=BOUND_S)
    took = time.monotonic() - t0
    assert p.returncode == 0, err
    lines = [ln for ln in out.splitlines() if ln != "cycle"]
    expected = ["motors stopped", "closed last-opened", "closed first-opened"]
    if phase == "running":
        expected = ["motors stopped", "loop ended", "closed last-opened", "closed first-opened"]
    # the guard thread stops the motors while the main thread leaves the loop: both orders of
    # those two are right; the closers come after both, last-opened first
    assert sorted(lines[:2]) == sorted(expected[:2]) and lines[2:] == expected[2:], out
    assert f"{sig.name}: stopping" in err and f"stopped ({sig.name}" in err, err
    assert took < BOUND_S  # the 0.02 Hz loop did not wait out its 50 s period


def test_an_exception_takes_the_same_path_and_exits_1():
    p = _spawn(LIFECYCLE_CHILD, "error")
    out, err = p.communicate(timeout=BOUND_S)
    assert p.returncode == 1
    assert out.splitlines() == ["ready", "motors stopped", "closed last-opened", "closed first-opened"]
    assert "stopping after an error: RuntimeError: boom" in err


def test_a_closer_that_hangs_cannot_keep_the_process_alive():
    code = """
    import logging, time
    from robotnav.runtime.lifecycle import Lifecycle
    logging.basicConfig(level=logging.INFO)
    with Lifecycle("child", hard_exit_after_s=0.5) as lc:
        lc.closing(lambda: time.sleep(60), "a stuck driver")
        print("ready", flush=True)
        time.sleep(60)
    """
    p = _spawn(code)
    _read_until(p, "ready")
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=BOUND_S)
    assert p.returncode == 0
    assert "still closing (a stuck driver)" in err and "exiting now" in err


def test_a_stop_signal_that_lands_where_python_drops_the_exception_still_unwinds_start_up():
    # an import's module-lock weakref callback is where a Ctrl-C during loading was lost: the
    # handler's StopRequested is raised inside the callback, which Python drops ("Exception
    # ignored ... Traceback"), and start-up went on until the hard exit
    code = """
    import logging, os, signal, sys, time, weakref
    from robotnav.runtime.lifecycle import Lifecycle
    logging.basicConfig(level=logging.INFO)

    class Obj:
        pass

    def callback(_ref):
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(200000):  # the Python handler runs here, inside the callback
            pass

    def run():
        with Lifecycle("child", hard_exit_after_s=60.0) as lc:
            lc.on_stop(lambda: print("motors stopped", flush=True))
            o = Obj()
            ref = weakref.ref(o, callback)
            del o
            t0 = time.monotonic()
            while time.monotonic() - t0 < 30:  # start-up work
                time.sleep(0.01)
            print("start-up went on", flush=True)
            return 5
        return lc.exit_status

    sys.exit(run())
    """
    p = _spawn(code)
    out, err = p.communicate(timeout=BOUND_S + 40)
    assert p.returncode == 0, err
    assert "motors stopped" in out and "start-up went on" not in out, out
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert "stopped (SIGTERM during start-up)" in err and "also received" not in err, err


def test_the_stop_flag_wakes_a_waiter_in_another_thread_and_stays_set():
    flag = StopFlag()
    woke = threading.Event()
    t = threading.Thread(target=lambda: flag.wait(60) and woke.set())
    t.start()
    flag.set("test")
    t.join(BOUND_S)
    assert woke.is_set() and flag.is_set() and flag.wait(0) and flag.reason == "test"
    flag.close()


def test_lifecycle_restores_the_previous_handlers():
    before = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    with Lifecycle("in-process") as lc:
        assert all(signal.getsignal(s) == lc._on_signal for s in STOP_SIGNALS)
    assert {s: signal.getsignal(s) for s in STOP_SIGNALS} == before
    assert lc.exit_status == 0 and lc.why == "finished"


# --- the loop's sleep is interruptible on every clock -----------------------------------------
class _Count:
    def __init__(self):
        self.n = 0

    def cycle(self, now, stages):
        self.n += 1
        return True


@pytest.mark.parametrize("clock", [MonotonicClock, PacedSimClock], ids=["real clock", "paced sim clock"])
def test_a_stop_ends_a_slow_loop_without_waiting_out_its_period(clock):
    body = _Count()
    loop = ControlLoop(clock(), body, rate_hz=0.02)  # 50 s period
    t = threading.Thread(target=loop.run)
    t.start()
    wait_for(lambda: body.n == 1, BOUND_S, "the first cycle")
    loop.request_stop()
    t.join(BOUND_S)
    assert not t.is_alive() and body.n == 1


# --- the planner child dies with its parent ---------------------------------------------------
PLANNER_PARENT = """
import time
from robotnav.navigation.plan_process import ProcessPlanWorker

def plan(grid, start, goal, dyn):
    return None

w = ProcessPlanWorker(deterministic=False, latency_s=0.0, plan_fn=plan)
print(w._proc.pid, flush=True)
time.sleep(60)
"""


def test_a_sigkilled_parent_leaves_no_planner_child():
    p = _spawn(PLANNER_PARENT)
    child = int(p.stdout.readline())
    assert not _gone(child)
    t0 = time.monotonic()
    p.kill()
    p.wait(BOUND_S)
    wait_for(lambda: _gone(child), BOUND_S, "the planner child to die with its parent")
    print(f"planner child gone {time.monotonic() - t0:.3f} s after SIGKILL of its parent")


def test_the_planner_child_exits_on_eof_when_the_parent_closes_its_end():
    from robotnav.navigation.plan_process import ProcessPlanWorker

    w = ProcessPlanWorker(deterministic=False, latency_s=0.0, plan_fn=lambda *a: None)
    proc = w._proc
    w._conn.close()  # the parent's end goes away without a word, as when the parent dies
    proc.join(BOUND_S)
    assert proc.exitcode == 0  # EOF seen: the child does not hold the parent's end itself


def test_the_planner_child_ignores_the_stop_signals_its_parent_handles():
    from robotnav.navigation.plan_process import ProcessPlanWorker

    w = ProcessPlanWorker(deterministic=False, latency_s=0.0, plan_fn=lambda *a: None)
    def ignored():
        with open(f"/proc/{w._proc.pid}/status") as f:
            mask = int(next(ln for ln in f if ln.startswith("SigIgn:")).split()[1], 16)
        return all(mask & (1 << (s - 1)) for s in STOP_SIGNALS)

    try:
        wait_for(ignored, BOUND_S, "the child to set itself up")
        for s in STOP_SIGNALS:  # SIGTERM, SIGHUP, SIGQUIT would kill it in the kernel at once
            os.kill(w._proc.pid, s)
        w._proc.join(1.0)
        assert w._proc.is_alive()
    finally:
        w.close()
    assert w._proc is None


# --- one owner per device ---------------------------------------------------------------------
def test_a_second_opener_of_a_serial_port_is_refused_naming_the_holder():
    master, slave = os.openpty()
    path = os.ttyname(slave)
    first = open_serial("lidar", path, baudrate=115200)
    try:
        with pytest.raises(DeviceBusy) as ei:
            open_serial("lidar", path, baudrate=115200)
        assert ei.value.exit_status == 2 and ei.value.holder == os.getpid() == lock_holder(path)
        assert str(ei.value).startswith(f"lidar: {path} is in use by process {os.getpid()}")
    finally:
        first.close()
        os.close(master)
        os.close(slave)


def test_a_motor_port_stays_claimed_while_its_link_reconnects():
    # a link timeout closes the port and reopens it after a backoff: a probe in that gap took the
    # running robot's motor port (found on a loaded machine by test_lifecycle_run)
    from drivers.devlock import claim_serial
    from drivers.motors.mcu_serial import SerialTransport

    master, slave = os.openpty()
    path = os.ttyname(slave)
    t = SerialTransport(path, 115200)
    try:
        t.connect()
        t.disconnect()  # what the link does when it goes down, before reconnecting
        probe = subprocess.run([sys.executable, "-m", "robotnav", "probe", "motors", "--port", path],
                               cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=BOUND_S)
        assert probe.returncode == 2, probe.stderr
        assert f"motors: {path} is in use by process {os.getpid()}" in probe.stderr, probe.stderr
        t.connect()  # our own reconnect is not refused
        t.release()  # the end of the session gives the port up
        claim_serial("probe", path).release()
    finally:
        t.release()
        os.close(master)
        os.close(slave)


def test_a_forked_child_gives_up_the_device_claims_it_inherited(tmp_path):
    # a fork shares the claim's open file description: a planner child keeping it would hold the
    # port after the robot released it
    code = f"""
    import os, time
    from drivers.devlock import DeviceBusy, claim_serial
    from robotnav.navigation.plan_process import close_inherited_devices
    claim = claim_serial("motors", "/dev/null", {str(tmp_path)!r})
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        close_inherited_devices(keep=(w,))
        os.write(w, b"!")
        time.sleep(30)
        os._exit(0)
    os.read(r, 1)
    claim.release()
    try:
        claim_serial("probe", "/dev/null", {str(tmp_path)!r}).release()
        print("free", flush=True)
    except DeviceBusy as e:
        print("held:", e, flush=True)
    os.kill(pid, 9)
    """
    p = _spawn(code)
    out, err = p.communicate(timeout=BOUND_S)
    assert out.strip() == "free", (out, err)


def test_the_imu_claims_its_bus_address(tmp_path, monkeypatch):
    import smbus2

    from drivers.imu.fake_smbus import FakeMpu9250
    from drivers.imu.mpu9250 import Mpu9250

    clock = MonotonicClock()
    monkeypatch.setattr(smbus2, "SMBus", lambda bus: FakeMpu9250(clock=clock))
    params = Mpu9250.Params(bus=1, address=0x68, lock_dir=str(tmp_path))
    first = Mpu9250(params, DriverDeps(clock, threaded=False))
    first.open()
    try:
        second = Mpu9250(params, DriverDeps(clock, threaded=False))
        with pytest.raises(DeviceBusy, match=r"imu: I2C bus 1 address 0x68 is in use by process \d+"):
            second.open()
        other = Mpu9250(Mpu9250.Params(bus=1, address=0x69, lock_dir=str(tmp_path)), DriverDeps(clock, threaded=False))
        with pytest.raises(Exception) as ei:  # another address on the same bus is not blocked by the claim
            other.open()
        assert not isinstance(ei.value, DeviceBusy)
    finally:
        first.close()
    again = Mpu9250(params, DriverDeps(clock, threaded=False))
    again.open()  # released on close
    again.close()


def test_a_claim_held_by_another_process_names_it(tmp_path):
    code = f"""
    import time
    from drivers.devlock import claim_i2c
    claim_i2c("imu", 3, 0x68, {str(tmp_path)!r})
    print("held", flush=True)
    time.sleep(60)
    """
    p = _spawn(code)
    try:
        _read_until(p, "held")
        with pytest.raises(DeviceBusy) as ei:
            claim_i2c("imu", 3, 0x68, tmp_path)
        assert ei.value.holder == p.pid
    finally:
        p.kill()
        p.wait(BOUND_S)
    claim_i2c("imu", 3, 0x68, tmp_path).release()  # the kernel dropped the dead holder's lock


# --- emulators and probes check their arguments -----------------------------------------------
@pytest.mark.parametrize("module,args,key", [
    ("drivers.motors.emulator", ["--protocol-version", "999"], "--protocol-version"),
    ("drivers.motors.emulator", ["--node", "99"], "--node"),
    ("drivers.motors.emulator", ["--baud", "0"], "--baud"),
    ("drivers.motors.emulator", ["--flip", "2"], "--flip"),
    ("drivers.lidar.emulator", ["--model", "999"], "--model"),
    ("drivers.lidar.emulator", ["--rotation-hz", "0"], "--rotation-hz"),
])
def test_emulators_refuse_impossible_arguments_in_one_line(module, args, key):
    r = subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, env=ENV, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{key}: expected" in lines[0], r.stderr


@pytest.mark.parametrize("args,key", [
    (["--port", "/dev/null", "--node", "99"], "--node"),
    (["--port", "/dev/null", "--baud", "0"], "--baud"),
    (["--port", "/dev/null", "--timeout", "0"], "--timeout"),
    (["--port", "/dev/null", "--states", "0"], "--states"),
])
def test_the_motor_probe_refuses_impossible_arguments_in_one_line(args, key, capsys):
    import logging

    from robotnav import cli

    root = logging.getLogger()
    saved = root.handlers[:], root.level
    try:
        assert cli.main(["probe", "motors", *args]) == 2
    finally:  # the CLI points logging at capsys's stream, which closes after this test
        root.handlers[:], root.level = saved[0], saved[1]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"robotnav: {key}: expected")


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGQUIT, signal.SIGTERM, signal.SIGINT],
                         ids=lambda s: s.name)
def test_the_motor_emulator_removes_its_symlink_on_every_stop_signal(sig):
    p = subprocess.Popen([sys.executable, "-m", "drivers.motors.emulator"], cwd=ROOT, env=ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    path = p.stdout.readline().strip()
    assert os.path.islink(path)
    p.send_signal(sig)
    _, err = p.communicate(timeout=BOUND_S)
    assert p.returncode == 0, err
    assert not os.path.lexists(path) and not os.path.exists(os.path.dirname(path))


# --- the handshake on a loaded machine --------------------------------------------------------
def test_the_handshake_succeeds_with_two_cpu_bound_processes_beside_it():
    from drivers.motors.emulator import SerialEmulator
    from drivers.motors.mcu_serial import McuSerial

    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        time.sleep(0.2)  # let them get going (load, not a timing margin)
        with SerialEmulator() as emu:
            d = McuSerial(McuSerial.Params(port=emu.path), DriverDeps(MonotonicClock(), counts_per_rev=1320))
            d.open()  # the defaults: 2 s handshakes, three attempts
            try:
                assert d.link.up and d.version() is not None
                print(f"handshake answered in {d.open_wait_s:.3f} s (attempt {d.open_attempts_used}) "
                      f"beside two CPU hogs")
            finally:
                d.close()
    finally:
        for h in hogs:
            h.kill()
            h.wait()


def test_an_mcu_slow_to_answer_is_retried_with_backoff_and_the_wait_is_reported():
    from drivers.motors.emulator import SerialEmulator
    from drivers.motors.mcu_serial import McuSerial

    with SerialEmulator() as emu:
        emu.faults.silent = True  # hears the HELLOs, does not answer: a busy or booting MCU
        d = McuSerial(McuSerial.Params(port=emu.path), DriverDeps(MonotonicClock(), counts_per_rev=1320))
        opened: list = []
        t = threading.Thread(target=lambda: (d.open(), opened.append(True)))
        t.start()
        # one 2 s handshake sends at most 21 HELLOs (one per 0.1 s): past that, it is a retry
        wait_for(lambda: emu.firmware.hellos > 21, BOUND_S, "a second handshake attempt")
        emu.faults.silent = False
        t.join(BOUND_S)
        try:
            assert opened and d.link.up
            assert d.open_attempts_used >= 2 and d.open_wait_s > 2.0
        finally:
            d.close()


def test_the_start_is_logged_with_the_process_age_the_startup_bench_reads():
    probe = textwrap.dedent("""
        import logging, sys, time
        from robotnav.runtime.lifecycle import Lifecycle, process_age_s
        logging.basicConfig(level=logging.INFO, stream=sys.stderr)
        time.sleep(0.3)
        with Lifecycle("probe") as lc:
            lc.running()
        print(process_age_s())
    """)
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=True)
    elapsed = time.monotonic() - t0
    from robotnav.bench.startup import RUNNING

    m = RUNNING.search(proc.stderr.encode())
    assert m, proc.stderr
    logged, after = float(m.group(1)), float(proc.stdout.strip())
    # from the process's creation (to the clock tick: 10 ms), not from the import; logged to 10 ms
    assert 0.3 <= logged <= after + 0.006 and after <= elapsed + 0.011
