"""``robotnav probe lidar`` against the emulator, with garbage injected while it reads."""

from __future__ import annotations

import json
import threading

import pytest

from drivers.lidar.emulator import RPLidarEmulator
from robotnav.cli import main


def test_probe_lidar_completes_its_scans_through_garbage(tmp_path, capsys):
    out = tmp_path / "probe.json"
    stop = threading.Event()
    with RPLidarEmulator(model=0x18, firmware=(1, 29), rotation_hz=10.0) as emu:
        def pester():
            while not stop.wait(0.3):
                emu.inject_garbage(b"\x13\x37")

        t = threading.Thread(target=pester)
        t.start()
        try:
            rc = main(["probe", "lidar", "--port", emu.path, "--scans", "6", "--json", str(out)])
        finally:
            stop.set()
            t.join()
        garbage = emu.stats["garbage_bytes"]
    text = capsys.readouterr().out
    assert rc == 0
    assert "RPLidar A1 (model 0x18)" in text and "firmware: 1.29" in text
    assert "health:   Good" in text and "scan 6:" in text
    report = json.loads(out.read_text())
    assert len(report["scans"]) == 6
    assert garbage > 0 and report["errors_recovered"] >= 1
    assert report["mean_hz"] == pytest.approx(10.0, rel=0.3)
    assert all(abs(s["points"] - 200) <= 5 for s in report["scans"])


def test_probe_lidar_bad_arguments_exit_2(capsys):
    assert main(["probe", "lidar", "--port", "/dev/null", "--scans", "0"]) == 2
    assert "--scans" in capsys.readouterr().err


def test_probe_lidar_missing_port_is_one_line(capsys):
    rc = main(["probe", "lidar", "--port", "/dev/no-such-lidar", "--scans", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1
    assert err[-1].startswith("robotnav: lidar on /dev/no-such-lidar")
