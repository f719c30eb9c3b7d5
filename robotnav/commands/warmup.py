"""``robotnav warmup``: compile every numba kernel once and store it in numba's cache.

Run it once after installing (the service's ``ExecStartPre`` may run it too: with a warm cache it
only loads). Afterwards no start of ``robotnav run`` compiles anything: each kernel module's
``warm_up()`` loads its kernels from the cache. The cache is numba's own: ``NUMBA_CACHE_DIR`` if
set (or ``--cache-dir``), else ``__pycache__`` beside the sources.
"""

from __future__ import annotations

import os
import time

#: every module with njit kernels -> the function that compiles (or loads) all of them
KERNELS = {
    "robotnav.planning._kernels": "robotnav.planning:warm_up",
    "robotnav.localization._kernels": "robotnav.localization._kernels:warm_up",
    "robotnav.localization.beam_check": "robotnav.localization.beam_check:warm_up",
    "robotnav.localization._ekf_kernels": "robotnav.localization._ekf_kernels:warm_up",
    "robotnav.sim.raycast": "robotnav.sim.raycast:warm_up",
    "robotnav.control.fused": "robotnav.control.fused:warm_up",
    "robotnav.navigation._room_kernel": "robotnav.navigation._room_kernel:warm_up",
    "robotnav.navigation._path_kernels": "robotnav.navigation._path_kernels:warm_up",
    "robotnav.perception._scan_kernels": "robotnav.perception._scan_kernels:warm_up",
    "robotnav.perception._costmap_kernels": "robotnav.perception._costmap_kernels:warm_up",
    "robotnav.perception._track_kernels": "robotnav.perception._track_kernels:warm_up",
}


def add_parser(sub):
    p = sub.add_parser("warmup", help="compile the numba kernels once into the cache (run after installing)")
    p.add_argument("--cache-dir", metavar="DIR",
                   help="numba cache directory (default: $NUMBA_CACHE_DIR, else beside the sources)")
    return p


def run(args) -> int:
    import importlib

    if args.cache_dir:
        os.environ["NUMBA_CACHE_DIR"] = args.cache_dir  # read by numba when it is first imported
    where = os.environ.get("NUMBA_CACHE_DIR") or "__pycache__ beside the sources"
    print(f"numba cache: {where}")
    total = 0.0
    for module_name, target in KERNELS.items():
        mod_name, _, fn_name = target.partition(":")
        try:
            fn = getattr(importlib.import_module(mod_name), fn_name)
        except ModuleNotFoundError as e:
            if e.name == mod_name:
                continue  # kernel module not in this build
            raise
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        total += dt
        print(f"  {module_name:34s} {dt:7.2f} s")
    print(f"warm: {total:.2f} s in all")
    return 0
