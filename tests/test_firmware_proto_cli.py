"""``python -m firmware_proto decode|encode`` and ``robotnav probe motors``."""

import json
import logging
import subprocess
import sys

import pytest

from drivers.motors.emulator import SerialEmulator
from firmware_proto.__main__ import decode_stream, encode_records, main
from robotnav import cli

RECORDS = [
    {"seq": 10, "messages": [{"name": "WHEEL_CMD", "signals": {"seq": 3, "fl_radps": 1.5, "fr_radps": -1.5,
                                                                "rl_radps": 0.0, "rr_radps": 40.955}}]},
    {"seq": 11, "messages": [{"name": "HEARTBEAT", "signals": {"counter": 200}},
                             {"name": "STOP", "signals": {"seq": 4}}]},
]


def test_encode_decode_round_trip_through_the_cli(tmp_path):
    src = tmp_path / "in.jsonl"
    src.write_text("\n".join(json.dumps(r) for r in RECORDS) + "\n")
    r = subprocess.run([sys.executable, "-m", "firmware_proto", "encode", str(src), "-o", str(tmp_path / "x.bin")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "firmware_proto", "decode", str(tmp_path / "x.bin")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    out = [json.loads(line) for line in r.stdout.splitlines()]
    assert [o["seq"] for o in out] == [10, 11]
    for got, want in zip(out, RECORDS, strict=True):
        assert [m["name"] for m in got["messages"]] == [m["name"] for m in want["messages"]]
        for gm, wm in zip(got["messages"], want["messages"], strict=True):
            assert gm["signals"] == {k: _approx(v) for k, v in wm["signals"].items()}
    assert "2 good frames, 0 bad" in r.stderr


class _approx(float):
    def __eq__(self, other):
        return abs(float(self) - float(other)) < 1e-9


def test_decode_counts_and_reports_bad_frames(tmp_path, capsys):
    data = bytearray(encode_records([json.dumps(r) for r in RECORDS], "mem"))
    data[3] ^= 0x01  # corrupt the first frame
    f = tmp_path / "cap.bin"
    f.write_bytes(bytes(b"\x13\x37" + data + b"\x05\x01"))  # leading garbage joins frame 1; a tail
    assert main(["decode", str(f)]) == 0
    captured = capsys.readouterr()
    lines = [json.loads(x) for x in captured.out.splitlines()]
    assert "error" in lines[0] and lines[1]["seq"] == 11 and lines[-1]["error"] == "incomplete"
    assert "1 good frames, 2 bad" in captured.err


def test_decode_output_feeds_encode_unchanged():
    wire = encode_records([json.dumps(r) for r in RECORDS], "mem")
    decoded = [json.dumps(rec) for rec in decode_stream(wire)]
    assert encode_records(decoded, "mem") == wire


def test_encode_rejects_bad_input_with_one_line(tmp_path, capsys):
    f = tmp_path / "bad.jsonl"
    f.write_text('{"messages": [{"name": "WHEEL_CMD", "signals": {"seq": 1}}]}\n')
    assert main(["encode", str(f), "-o", str(tmp_path / "o.bin")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"firmware_proto: {f}:1:") and "\n" not in err
    f.write_text("not json\n")
    assert main(["encode", str(f), "-o", str(tmp_path / "o.bin")]) == 2
    assert "invalid JSON" in capsys.readouterr().err


@pytest.fixture
def restore_logging():
    """cli.main() reconfigures the root logger onto this test's captured stderr; undo that."""
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)


def test_probe_prints_version_status_and_wheel_states(capsys, restore_logging):
    with SerialEmulator(baud=1_000_000) as emu:
        rc = cli.main(["probe", "motors", "--port", emu.path, "--states", "3"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "protocol 1, firmware 1.0.0" in out
    assert "status: mode idle, faults none, battery 12.00 V" in out
    assert out.count("wheel state t=") == 3


def test_probe_of_a_missing_port_is_one_line(tmp_path, capsys, restore_logging):
    rc = cli.main(["probe", "motors", "--port", str(tmp_path / "ttyNONE"), "--timeout", "0.1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and err[-1].startswith("robotnav: motors: cannot open")
