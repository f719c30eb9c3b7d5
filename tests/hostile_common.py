"""Shared by the tests/test_hostile_*.py files: run the CLI in-process and check its refusal."""

from __future__ import annotations

import contextlib
import pathlib
import tracemalloc

from robotnav.cli import main

ROOT = pathlib.Path(__file__).resolve().parents[1]
SIM_YAML = ROOT / "config" / "sim.yaml"
LAB_MAP = ROOT / "config" / "maps" / "lab.yaml"
LAB_SCENARIO = ROOT / "config" / "scenarios" / "lab_static.yaml"


def refused(capsys, *argv: str, status: int = 2, before_work: bool = False) -> str:
    """Run ``robotnav ARGV``; assert the exit status and exactly one stderr line, no traceback;
    return that line. ``before_work``: nothing was printed on stdout either (no result)."""
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == status, (code, out, err)
    assert len(lines) == 1, err
    assert lines[0].startswith("robotnav: ") and "Traceback" not in err, err
    if before_work:
        assert out == "", out
    return lines[0]


@contextlib.contextmanager
def memory_peak_below(limit_bytes: int):
    """Python and numpy allocations inside the block peak below ``limit_bytes``."""
    tracemalloc.start()
    try:
        yield
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < limit_bytes, f"peak allocation {peak / 1e6:.1f} MB"
