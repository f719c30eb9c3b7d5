"""Where numba caches the compiled planner and ray-casting loops, decided before numba is imported.

numba caches next to the source (``__pycache__``) when it can write there, else in the user's
cache directory; with neither (an installed tree owned by root, run by a system user without a
home: the robot's service) importing a ``cache=True`` function raises ``RuntimeError: cannot
cache function ...: no locator available``. So: ``$NUMBA_CACHE_DIR`` if it is writable, else
systemd's ``$CACHE_DIRECTORY/numba``, else numba's own choice when the source tree is writable,
else ``$XDG_CACHE_HOME`` / ``~/.cache`` ``/robotnav/numba``, else a private temporary directory. A
configured location that is not writable costs one warning line, never a traceback.
"""

from __future__ import annotations

import logging
import os
import pathlib
import tempfile
from typing import Callable, MutableMapping

log = logging.getLogger(__name__)

_PACKAGE = pathlib.Path(__file__).resolve().parents[1]


def _usable(path: pathlib.Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(path, os.W_OK | os.X_OK)


def choose_cache_dir(environ: MutableMapping[str, str], *,
                     usable: Callable[[pathlib.Path], bool] = _usable,
                     source_writable: Callable[[], bool] | None = None) -> tuple[str | None, str]:
    """``(NUMBA_CACHE_DIR to set, or None for numba's default; a warning, or '')``."""
    problem = ""
    configured = environ.get("NUMBA_CACHE_DIR", "")
    if configured:
        if usable(pathlib.Path(configured)):
            return configured, ""
        problem = f"NUMBA_CACHE_DIR={configured} is not writable"
    candidates = []
    if environ.get("CACHE_DIRECTORY"):  # systemd's CacheDirectory=
        candidates.append(pathlib.Path(environ["CACHE_DIRECTORY"].split(":")[0]) / "numba")
    if not problem and not candidates:
        writable = source_writable() if source_writable is not None else os.access(_PACKAGE, os.W_OK)
        if writable:
            return None, ""  # numba caches next to the source, as in a checkout
    xdg = environ.get("XDG_CACHE_HOME") or (os.path.join(environ["HOME"], ".cache") if environ.get("HOME") else "")
    if xdg:
        candidates.append(pathlib.Path(xdg) / "robotnav" / "numba")
    candidates.append(pathlib.Path(tempfile.gettempdir()) / f"robotnav-numba-{os.getuid()}")
    for p in candidates:
        if usable(p):
            return str(p), problem and f"{problem}: caching compiled code in {p} instead"
    return None, f"{problem or 'no writable place for its cache'}; the first start compiles again every time"


def setup(environ: MutableMapping[str, str] | None = None) -> str | None:
    """Set ``NUMBA_CACHE_DIR`` (in the process's environment by default) before numba is imported.
    A configured location that is not writable is one warning line. Returns what was set."""
    env = os.environ if environ is None else environ
    path, warning = choose_cache_dir(env)
    if path is not None:
        env["NUMBA_CACHE_DIR"] = path
    if warning:
        log.warning("numba: %s", warning)
    return path
