"""The bundled configurations, maps, scenarios and missions, found wherever robotnav is installed.

In a source tree or an editable install they are the repository's ``config/``; a built wheel
carries them as package data in ``robotnav/_bundled/`` (setup.py's build step copies them). A
bare name (``sim``, ``lab``: no directory, no ``.yaml``) is looked up there; anything else is a
path, used as given. Import-light (no numpy): the client commands use it.
"""

from __future__ import annotations

import pathlib

from robotnav.core.errors import UsageError

_PACKAGE = pathlib.Path(__file__).resolve().parents[1]  # .../robotnav

KINDS = {"config": "", "map": "maps", "scenario": "scenarios", "mission": "missions"}


def data_dir() -> pathlib.Path:
    """``robotnav/_bundled`` when installed from a wheel, else the source tree's ``config/``."""
    installed = _PACKAGE / "_bundled"
    if installed.is_dir():
        return installed
    return _PACKAGE.parent / "config"


def is_bare_name(arg: str) -> bool:
    return "/" not in arg and not arg.endswith((".yaml", ".yml")) and arg not in (".", "..")


def bundled(kind: str) -> pathlib.Path:
    """The directory of one kind of bundled file (``config``, ``map``, ``scenario``, ``mission``)."""
    return data_dir() / KINDS[kind]


def names(kind: str) -> list[str]:
    d = bundled(kind)
    return sorted(p.stem for p in d.glob("*.yaml")) if d.is_dir() else []


def resolve(kind: str, arg: str | pathlib.Path, option: str = "") -> pathlib.Path:
    """A bare name → the bundled file of that kind (UsageError naming the known ones if there is
    none); a path → itself."""
    s = str(arg)
    if not is_bare_name(s):
        return pathlib.Path(s)
    p = bundled(kind) / f"{s}.yaml"
    if p.is_file():
        return p
    if pathlib.Path(s).is_file():  # a file of that name in the current directory
        return pathlib.Path(s)
    where = f"{option}: " if option else ""
    known = ", ".join(names(kind)) or "none"
    raise UsageError(f"{where}no bundled {kind} named {s!r} (known: {known}); give a path to a file instead")
