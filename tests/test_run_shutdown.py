"""`robotnav run` stops the motors when it ends: on SIGTERM, on SIGINT and at a normal end.

The command runs in this process (signals are delivered to the main thread, where pytest runs the
test) with the simulated lidar and IMU and the mock MCU, which records every command it receives:
the test sees what really reached the motors, not what the log says. The mock's close does not
stop the wheels (an MCU keeps driving until its watchdog trips), so the command must stop them
itself before it lets go of the drivers.
"""

import os
import signal
import threading

import numpy as np
import pytest
import yaml

import drivers.mock
from robotnav.cli import main
from tests.helpers import wait_for

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


@pytest.fixture
def args(tmp_path):
    cfg = yaml.safe_load((ROOT / "config/sim.yaml").read_text())
    cfg["drivers"]["motors"] = {"backend": "mock"}
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return ["run", "--config", str(path), "--map", str(ROOT / "config/maps/lab.yaml"),
            "--goal", "6", "1.5", "--initial-pose", "1", "1", "0"]


@pytest.fixture
def motors(monkeypatch):
    """The mock MCUs the command builds (the backend is looked up by name when the config loads)."""
    made = []

    class Recording(drivers.mock.MockMotors):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(drivers.mock, "MockMotors", Recording)
    return made


def _moving(cmd) -> bool:
    return bool(np.any(np.asarray(cmd) != 0.0))


def _driving(made) -> bool:
    return bool(made) and any(_moving(c) for _, c in list(made[0].sent))


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stops_the_motors_and_the_command_exits_0(motors, args, signum):
    at_signal = []

    def send():
        wait_for(lambda: _driving(motors), 60.0, "the robot to drive")
        at_signal.append(len(motors[0].sent))
        os.kill(os.getpid(), signum)

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    status = main(args)
    sender.join(timeout=5.0)
    assert at_signal, "the robot never drove"
    assert status == 0
    sent = motors[0].sent
    after = [c for _, c in sent[at_signal[0]:]]
    assert after and not _moving(after[-1]), "the last command the motors got was not a stop"


def test_a_normal_end_stops_the_motors(motors, args):
    assert main([*args, "--max-cycles", "40"]) == 0
    sent = motors[0].sent
    assert any(_moving(c) for _, c in sent), "the robot never drove: this test could not fail"
    assert not _moving(sent[-1][1])
