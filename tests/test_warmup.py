"""``robotnav warmup`` warms every compiled kernel of the project."""

from __future__ import annotations

import os
import pathlib
import re
import subprocess
import sys

from robotnav.core.compiled import KERNEL_MODULES as KERNELS

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_every_module_with_compiled_kernels_is_warmed():
    with_kernels = set()
    for path in (ROOT / "robotnav").rglob("*.py"):
        if re.search(r"^@(kernel|(numba\.)?njit)\b", path.read_text(), re.MULTILINE):
            rel = path.relative_to(ROOT).with_suffix("")
            with_kernels.add(".".join(rel.parts))
    assert with_kernels, "no njit kernels found: the search is broken"
    assert with_kernels <= set(KERNELS), f"not warmed by robotnav warmup: {sorted(with_kernels - set(KERNELS))}"


def test_warmup_runs_each_kernel_module(tmp_path):
    # interpreted (NUMBA_DISABLE_JIT): checks the wiring and the warm-up calls, not the compiler
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-m", "robotnav", "warmup", "--jit-only", "--cache-dir", str(tmp_path)],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert str(tmp_path) in out.stdout
    for name in ("robotnav.planning._kernels", "robotnav.localization._kernels", "robotnav.sim.raycast"):
        assert name in out.stdout
