"""numba's cache on the robot: a system user without a home and a read-only install must get a
writable cache (systemd's CacheDirectory=), and a configured location that is not writable is
one warning line and a fallback, never ``RuntimeError: ... no locator available``."""

import os
import pathlib
import subprocess
import sys

from robotnav.runtime.numba_cache import choose_cache_dir

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _usable_except(*bad):
    return lambda p: not any(str(p).startswith(b) for b in bad)


def test_choice_order():
    ok = _usable_except()
    assert choose_cache_dir({"NUMBA_CACHE_DIR": "/x"}, usable=ok) == ("/x", "")
    assert choose_cache_dir({"CACHE_DIRECTORY": "/var/cache/robotnav"}, usable=ok,
                            source_writable=lambda: True) == ("/var/cache/robotnav/numba", "")
    assert choose_cache_dir({"HOME": "/home/me"}, usable=ok, source_writable=lambda: True) == (None, "")
    assert choose_cache_dir({"HOME": "/home/me"}, usable=ok, source_writable=lambda: False) == (
        "/home/me/.cache/robotnav/numba", "")
    path, warning = choose_cache_dir({}, usable=ok, source_writable=lambda: False)  # no home at all
    assert "robotnav-numba-" in path and warning == ""
    path, warning = choose_cache_dir({"NUMBA_CACHE_DIR": "/ro/numba", "CACHE_DIRECTORY": "/var/cache/robotnav"},
                                     usable=_usable_except("/ro"))
    assert path == "/var/cache/robotnav/numba"
    assert warning == "NUMBA_CACHE_DIR=/ro/numba is not writable: caching compiled code in /var/cache/robotnav/numba instead"


# numba's own locators made to fail as they do for a home-less user of a root-owned install
REPRO = r"""
import logging, os, sys
logging.basicConfig(level=logging.WARNING, format="%(message)s")
os.environ.pop("HOME", None)
if sys.argv[1] == "setup":  # what robotnav's CLI does before any command imports numba
    from robotnav.runtime import numba_cache
    os.environ["NUMBA_CACHE_DIR"] = "/dev/null/numba"  # configured, but cannot exist
    numba_cache.setup()
from numba.core import caching
def nowhere(self):
    raise PermissionError("read-only")
for name in ("InTreeCacheLocator", "_InTreeCacheLocator", "UserWideCacheLocator", "_UserWideCacheLocator"):
    if hasattr(caching, name):
        getattr(caching, name).ensure_cache_path = nowhere
import robotnav.planning._kernels
print("imported; cache in", os.environ.get("NUMBA_CACHE_DIR"))
"""


def test_a_home_less_user_of_a_read_only_install_does_not_crash():
    # the kernels compiled just in time (no ahead-of-time extension, or one of other sources)
    env = dict(os.environ, ROBOTNAV_KERNELS="jit")
    r = subprocess.run([sys.executable, "-c", REPRO, "bare"], capture_output=True, text=True, timeout=120, cwd=ROOT,
                       env=env)
    assert r.returncode != 0 and "no locator available" in r.stderr  # the crash, reproduced
    r = subprocess.run([sys.executable, "-c", REPRO, "setup"], capture_output=True, text=True, timeout=120, cwd=ROOT,
                       env=env)
    assert r.returncode == 0, r.stderr
    assert "imported; cache in" in r.stdout and "robotnav-numba-" in r.stdout
    assert r.stderr.strip().splitlines() == [
        r.stderr.strip()] and "numba: NUMBA_CACHE_DIR=/dev/null/numba is not writable" in r.stderr
    assert "Traceback" not in r.stderr
