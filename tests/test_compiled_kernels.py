"""The ahead-of-time kernel extension (robotnav.core.compiled): same results as the JIT, no numba
in the process, and a call with other argument types than it was built for falls back to the JIT
instead of reading the wrong memory.

Each case runs in a fresh interpreter: which kernels a process uses is decided once, at import.
The extension is built once for the current sources if it is not there (``robotnav warmup`` does
the same; ``make test`` runs it first).
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import pytest

from robotnav.core import compiled

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def extension() -> pathlib.Path:
    path = compiled.extension_path()
    if not path.exists():
        from robotnav.commands._kernel_build import build_in_child

        try:
            path, _ = build_in_child()
        except RuntimeError as e:  # no C compiler: the JIT is what runs, and is tested everywhere else
            pytest.skip(str(e))
    return path


def _python(code: str, mode: str, env_extra: dict | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, **{compiled.MODE_ENV: mode}, **(env_extra or {}))
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=600)


_SIM = """
import json, sys
from robotnav.cli import main
from robotnav.core import compiled
rc = main(["sim", "lab_dynamic", "--seed", "7", "--json", sys.argv[1]])
print(json.dumps({"rc": rc, "numba": "numba" in sys.modules, "extension": compiled.using_extension()}))
"""


def _sim(tmp_path, mode: str) -> tuple[dict, dict]:
    out = tmp_path / f"{mode}.json"
    proc = subprocess.run([sys.executable, "-c", _SIM, str(out)], cwd=ROOT, capture_output=True, text=True,
                          timeout=600, env=dict(os.environ, **{compiled.MODE_ENV: mode}))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "just in time from now on" not in proc.stderr, proc.stderr[-2000:]  # no fallback on the way
    run = json.loads(proc.stdout.strip().splitlines()[-1])
    figures = json.loads(out.read_text())
    for k in ("wall_s", "cycle_ms_p50", "cycle_ms_p99", "cycle_ms_max", "stage_ms", "overruns"):
        figures.pop(k, None)
    return run, figures


def test_a_mission_on_the_extension_equals_the_jit_and_imports_no_numba(extension, tmp_path):
    aot, aot_figures = _sim(tmp_path, "aot")
    jit, jit_figures = _sim(tmp_path, "jit")
    assert aot == {"rc": 0, "numba": False, "extension": True}
    assert jit == {"rc": 0, "numba": True, "extension": False}
    assert aot_figures == jit_figures  # the driven path included, float for float


_WRONG_TYPES = """
import sys
import numpy as np
from robotnav.core import compiled
from robotnav.navigation import _path_kernels as k
pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0]])
cum = np.array([0.0, 1.0, 3.0])
seg = np.array([1.0, 2.0])
s = np.array([0.5, 2.0])
right = k.points_at(pts, cum, seg, s)
print("extension", compiled.using_extension(), "numba" in sys.modules)
f32 = np.float32
wrong = k.points_at(pts.astype(f32), cum.astype(f32), seg.astype(f32), s.astype(f32))
print("after", compiled.using_extension(), "numba" in sys.modules)
print("same", np.allclose(right, wrong), right.tolist())
"""


def test_other_argument_types_fall_back_to_the_jit_with_a_warning(extension):
    proc = _python(_WRONG_TYPES, "auto")
    assert proc.returncode == 0, proc.stderr[-2000:]  # a float32 call on a float64 build: no crash
    lines = proc.stdout.splitlines()
    assert "extension True False" in lines
    assert "after False True" in lines
    assert "same True [[0.5, 0.0], [1.0, 1.0]]" in lines
    assert "points_at called with (float32[2d], float32[1d], float32[1d], float32[1d])" in proc.stderr
    assert "every kernel is compiled just in time from now on" in proc.stderr


def test_without_an_extension_for_these_sources_the_kernels_are_compiled_just_in_time(tmp_path):
    code = ("import sys\nfrom robotnav.core import compiled\nimport robotnav.localization._ekf_kernels as k\n"
            "k.warm_up()\nprint(compiled.using_extension(), 'numba' in sys.modules)")
    proc = _python(code, "auto", {"NUMBA_CACHE_DIR": str(tmp_path)})  # an empty cache: nothing built
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["False", "True"]
    proc = _python(code, "aot", {"NUMBA_CACHE_DIR": str(tmp_path)})
    assert proc.returncode != 0 and "no compiled kernels at" in proc.stderr
