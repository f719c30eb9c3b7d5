"""Outputs checked first: --json and --plot that cannot be written are refused before the work
starts, and a write that fails at the end is one line."""

from __future__ import annotations

import errno
import pathlib

import pytest
from hostile_common import LAB_MAP, LAB_SCENARIO, SIM_YAML, refused

from robotnav.core.errors import UsageError
from robotnav.core.outputs import check_output

PLAN = ("--start", "1", "1", "--goal", "7", "9")
pytestmark = pytest.mark.timeout(120)


def bad_paths(tmp_path) -> dict[str, tuple[str, str]]:
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    return {
        "under a regular file": (str(a_file / "out.json"), "cannot create the folder"),
        "a folder": (str(tmp_path), "is a folder, expected a file name"),
        "a read-only file system": ("/proc/robotnav-out.json", "cannot write into /proc"),
    }


@pytest.mark.parametrize("case", ["under a regular file", "a folder", "a read-only file system"])
def test_plan_refuses_an_unwritable_json_before_planning(capsys, tmp_path, case):
    path, problem = bad_paths(tmp_path)[case]
    line = refused(capsys, "plan", LAB_MAP, *PLAN, "--json", path, before_work=True)
    assert line.startswith("robotnav: --json: ") and problem in line, line


@pytest.mark.parametrize("case", ["under a regular file", "a read-only file system"])
def test_sim_refuses_an_unwritable_output_before_simulating(capsys, tmp_path, case):
    path, problem = bad_paths(tmp_path)[case]
    for option, value in (("--json", path), ("--plot", str(pathlib.Path(path).with_suffix(".png")))):
        line = refused(capsys, "sim", LAB_SCENARIO, "--config", SIM_YAML, option, value, before_work=True)
        assert line.startswith(f"robotnav: {option}: ") and problem in line, line


def test_a_plot_format_that_cannot_be_written_is_refused_first(capsys, tmp_path):
    line = refused(capsys, "plan", LAB_MAP, *PLAN, "--plot", str(tmp_path / "out.txt"), before_work=True)
    assert "--plot: expected a file name ending in .png, .pdf, .svg" in line


def test_bench_refuses_its_json_before_running(capsys):
    line = refused(capsys, "bench", "planning", "--json", "/proc/bench.json", before_work=True)
    assert "--json: cannot write into /proc" in line


def test_a_missing_folder_is_created_first(tmp_path):
    out = check_output(tmp_path / "new" / "deeper" / "x.json", "--json")
    assert out.parent.is_dir() and not out.exists()
    assert list(out.parent.iterdir()) == []  # the probe file is gone


def test_a_write_failing_at_the_end_is_one_line(capsys, tmp_path, monkeypatch):
    target = tmp_path / "p.json"
    real = pathlib.Path.write_text

    def full_disk(self, *a, **k):
        if self == target:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(self, *a, **k)

    monkeypatch.setattr(pathlib.Path, "write_text", full_disk)
    line = refused(capsys, "plan", LAB_MAP, *PLAN, "--json", str(target))
    assert line == f"robotnav: --json: cannot write {target} (No space left on device)"


def test_a_plot_failing_at_the_end_is_one_line(capsys, tmp_path, monkeypatch):
    import robotnav.planning.plot as plot

    def broken(*a, **k):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(plot, "plot_plans", broken)
    out = tmp_path / "p.png"
    line = refused(capsys, "plan", LAB_MAP, *PLAN, "--plot", str(out))
    assert line == f"robotnav: --plot: cannot write {out} (Permission denied)"


def test_an_empty_output_name_is_refused():
    with pytest.raises(UsageError, match="--json: expected a file name"):
        check_output("", "--json")
