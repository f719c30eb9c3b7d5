"""`robotnav run` stops the motors when it ends: on SIGTERM, on SIGINT and at a normal end.

The command runs in a child process (it ends a signalled run with ``os._exit``, which must not end
pytest) with the simulated lidar and IMU and the mock MCU, wrapped so that every command it
receives is appended to a file as it arrives: the test sees what really reached the motors, not
what the log says. The mock's close does not stop the wheels (an MCU keeps driving until its
watchdog trips), so the command must stop them itself before it lets go of the drivers.
"""

import json
import pathlib
import signal
import subprocess
import sys
import time

import pytest
import yaml

from tests.helpers import wait_for

ROOT = pathlib.Path(__file__).resolve().parents[1]

CHILD = """
import json, sys
import drivers.mock

LOG = open(sys.argv[1], "a", buffering=1)


class Recording(drivers.mock.MockMotors):
    def _send_command(self, wheel_speeds_radps):
        super()._send_command(wheel_speeds_radps)
        LOG.write(json.dumps([float(v) for v in self._speed]) + "\\n")

    def _send_stop(self):
        super()._send_stop()
        LOG.write(json.dumps([float(v) for v in self._speed]) + "\\n")


drivers.mock.MockMotors = Recording
from robotnav.cli import main

sys.exit(main(sys.argv[2:]))
"""


@pytest.fixture
def run_args(tmp_path):
    cfg = yaml.safe_load((ROOT / "config/sim.yaml").read_text())
    cfg["drivers"]["motors"] = {"backend": "mock"}
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return ["run", "--config", str(path), "--map", str(ROOT / "config/maps/lab.yaml"),
            "--goal", "6", "1.5", "--initial-pose", "1", "1", "0"]


def _start(tmp_path, run_args, *extra):
    script, log = tmp_path / "child.py", tmp_path / "sent.jsonl"
    script.write_text(CHILD)
    log.touch()
    p = subprocess.Popen([sys.executable, str(script), str(log), *run_args, *extra], cwd=ROOT,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    return p, log


def _sent(log: pathlib.Path) -> list[list[float]]:
    return [json.loads(line) for line in log.read_text().splitlines() if line.strip()]


def _moving(cmd) -> bool:
    return any(v != 0.0 for v in cmd)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_the_motors_and_the_command_exits_0(tmp_path, run_args, signum):
    p, log = _start(tmp_path, run_args)
    try:
        wait_for(lambda: any(_moving(c) for c in _sent(log)) or p.poll() is not None, 120.0,
                 "the robot to drive")
        assert p.poll() is None, "the run ended before it drove"
        n_at_signal = len(_sent(log))
        p.send_signal(signum)
        _, err = p.communicate(timeout=60.0)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 0, err
    after = _sent(log)[n_at_signal:]
    assert after and not _moving(after[-1]), "the last command the motors got was not a stop"


def test_a_normal_end_stops_the_motors(tmp_path, run_args):
    p, log = _start(tmp_path, run_args, "--max-cycles", "40")
    t0 = time.monotonic()
    _, err = p.communicate(timeout=180.0)
    assert p.returncode == 0, f"exit {p.returncode} after {time.monotonic() - t0:.1f} s: {err}"
    sent = _sent(log)
    assert any(_moving(c) for c in sent), "the robot never drove: this test could not fail"
    assert not _moving(sent[-1])
