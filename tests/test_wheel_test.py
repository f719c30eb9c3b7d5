"""The wheel test, ``robotnav probe motors --spin``, against the MCU emulator on a pty (real time:
the emulator is the hardware): every wheel right, then the motors of two wheels swapped and a
third reversed. Its verdicts come from the encoders, not from timing."""

import json

import pytest

from drivers.motors.emulator import BoardConfig, McuFirmware, SerialEmulator
from drivers.motors.emulator import main as emulator_main
from robotnav import cli

FL, FR, RL, RR = range(4)


@pytest.fixture(autouse=True)
def _restore_logging_and_signals():
    """cli.main points logging at this test's stream; the emulator's main sets signal handlers."""
    import logging
    import signal

    root = logging.getLogger()
    saved = root.handlers[:], root.level
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)}
    yield
    root.handlers[:], root.level = saved[0], saved[1]
    for s, h in handlers.items():
        signal.signal(s, h)


def probe(emu, tmp_path, *extra):
    out = tmp_path / "spin.json"
    where = ["--port", emu.path] if isinstance(emu, SerialEmulator) else \
        ["--can", emu.channel, "--interface", "virtual", "--node", str(emu.firmware.board.node_id)]
    status = cli.main(["probe", "motors", *where, "--spin", "--spin-time", "0.5", "--json", str(out), *extra])
    return status, json.loads(out.read_text())


def test_a_rightly_wired_base_passes(tmp_path, capsys):
    with SerialEmulator(McuFirmware(BoardConfig()), baud=1_000_000) as emu:
        status, res = probe(emu, tmp_path)
        fw = emu.firmware
    assert status == 0, capsys.readouterr()
    assert res["faults"] == []
    for w in res["wheels"]:
        assert w["verdict"] == "ok" and w["moved"] == w["wheel"]
        assert 0.7 * 3.0 < w["rate_radps"] < 1.2 * 3.0  # about the commanded 3 rad/s
        assert not w["runaway"]
    assert "every wheel turns the right way" in capsys.readouterr().out
    assert not fw.faults and not any(fw.setpoint)  # left stopped, no e-stop latched


def test_a_swapped_pair_and_a_reversed_motor_are_named(tmp_path, capsys):
    # front-left's motor on the rear-left port and back; front-right's leads reversed
    board = BoardConfig(motor_ports=(RL, FR, FL, RR), motor_reversed=(False, True, False, False))
    with SerialEmulator(McuFirmware(board), baud=1_000_000) as emu:
        status, res = probe(emu, tmp_path)
        fw = emu.firmware
        fw.advance(fw.t + 0.5)
        still = fw.snapshot()["omega"]
    out = capsys.readouterr().out
    assert status == 1, out
    by = {w["wheel"]: w for w in res["wheels"]}
    assert by["front_left"]["verdict"] == "swapped" and by["front_left"]["moved"] == "rear_left"
    assert by["rear_left"]["verdict"] == "swapped" and by["rear_left"]["moved"] == "front_left"
    assert by["front_right"]["verdict"] == "reversed" and by["front_right"]["rate_radps"] < 0
    assert by["rear_right"]["verdict"] == "ok" and by["rear_right"]["rate_radps"] > 0
    assert res["faults"] == ["front_left and rear_left are swapped (motor ports)",
                             "front_right is reversed (motor leads or encoder channels)"]
    assert "front_left and rear_left are swapped" in out and "front_right is reversed" in out
    assert abs(still).max() < 0.05  # the runaways were braked: the wheels stand still at the end
    assert "estop" not in fw.faults  # and the e-stop it used was cleared


def test_a_reversed_wheel_alone(tmp_path):
    board = BoardConfig(motor_reversed=(False, False, False, True))
    with SerialEmulator(McuFirmware(board), baud=1_000_000) as emu:
        status, res = probe(emu, tmp_path)
    assert status == 1
    assert [w["verdict"] for w in res["wheels"]] == ["ok", "ok", "ok", "reversed"]
    assert res["faults"] == ["rear_right is reversed (motor leads or encoder channels)"]


@pytest.mark.parametrize("args,key", [(["--spin-speed", "50"], "--spin-speed"), (["--spin-time", "0"], "--spin-time")])
def test_impossible_spin_arguments_are_one_line(args, key, capsys):
    assert cli.main(["probe", "motors", "--port", "/nonexistent", "--spin", *args]) == 2
    err = capsys.readouterr().err
    assert key in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("args", [["--swap", "fl"], ["--swap", "fl,fl"], ["--swap", "fl,xx"], ["--reverse", "left"]])
def test_the_emulator_refuses_impossible_wiring_faults(args, capsys):
    assert emulator_main(args) == 2
    assert args[0] in capsys.readouterr().err


def test_board_config_checks_its_wiring():
    with pytest.raises(ValueError):
        BoardConfig(motor_ports=(0, 0, 2, 3))
