"""``robotnav warmup``: compile every kernel once after installing, so no start compiles anything.

It builds the ahead-of-time kernel extension (:mod:`robotnav.core.compiled`: the robot's process
then imports neither numba nor LLVM), running each kernel module's ``warm_up()`` under numba's JIT
on the way, which fills numba's own cache too (the fallback when the extension is missing or out
of date). Both live in ``NUMBA_CACHE_DIR`` if set (or ``--cache-dir``), else ``__pycache__``
beside the sources. With the extension already built for these sources it only says so.
``--jit-only`` fills numba's cache and builds nothing (no C compiler needed).

The build needs a C compiler and Python's headers (``build-essential python3-dev`` on Raspberry Pi
OS). Without them it fails with one line and exit status 1; the stack still runs, compiling just
in time.
"""

from __future__ import annotations

import os
import time

from robotnav.core.compiled import MODE_ENV, warm_up_all


def add_parser(sub):
    p = sub.add_parser("warmup", help="compile the numba kernels once into the cache (run after installing)")
    p.add_argument("--cache-dir", metavar="DIR",
                   help="numba cache directory (default: $NUMBA_CACHE_DIR, else beside the sources)")
    p.add_argument("--jit-only", action="store_true",
                   help="only fill numba's cache (no ahead-of-time build, no C compiler needed)")
    return p


def run(args) -> int:
    if args.cache_dir:
        os.environ["NUMBA_CACHE_DIR"] = args.cache_dir  # read by numba when it is first imported
    where = os.environ.get("NUMBA_CACHE_DIR") or "__pycache__ beside the sources"
    print(f"numba cache: {where}")
    if not args.jit_only:
        return _build()
    os.environ[MODE_ENV] = "jit"  # read when the first kernel module is imported
    total = warm_up_all(lambda module, dt: print(f"  {module:38s} {dt:7.2f} s"))
    print(f"warm: {total:.2f} s in all")
    return 0


def _build() -> int:
    from robotnav.commands._kernel_build import build_in_child
    from robotnav.core import compiled

    path = compiled.extension_path()
    if path.exists():
        print(f"compiled kernels up to date: {path}")
        return 0
    t0 = time.perf_counter()
    try:
        built, progress = build_in_child()
    except RuntimeError as e:
        print(f"robotnav warmup: {e}; the stack still runs, compiling its kernels just in time")
        return 1
    print(progress, end="")
    print(f"compiled kernels: {built} ({time.perf_counter() - t0:.1f} s)")
    return 0
