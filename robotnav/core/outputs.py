"""Output files named on the command line (``--json``, ``--plot``, ``--record``, ...).

:func:`check_output` runs before the work starts: it creates the file's folder when missing (as
``mkdir -p``; ``make sim`` writes into a fresh ``out/``) and checks that the folder is writable
and the path is not a folder itself, so an hour-long run cannot end in a traceback because its
result has nowhere to go. :func:`write_output` (or the :func:`writing` context around a library's
own writer, such as matplotlib's ``savefig``) turns a failure at the end (disk full, the folder
removed meanwhile) into one line. Both raise :class:`~robotnav.core.errors.UsageError`.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import tempfile
from typing import Iterator

from robotnav.core.errors import UsageError


def _why(e: OSError) -> str:
    return e.strerror or type(e).__name__


PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg")


def check_output(path: str | os.PathLike[str] | None, option: str,
                 suffixes: tuple[str, ...] | None = None) -> pathlib.Path | None:
    """The output path, checked to be writable (its folder created if missing); None passes.
    ``suffixes``: the file endings the writer understands (a plot's format comes from it)."""
    if path is None:
        return None
    out = pathlib.Path(path)
    if str(path) == "" or out.name in ("", ".", ".."):
        raise UsageError(f"{option}: expected a file name, got {str(path)!r}")
    if suffixes is not None and out.suffix.lower() not in suffixes:
        raise UsageError(f"{option}: expected a file name ending in {', '.join(suffixes)}, got {str(path)!r}")
    folder = out.parent
    try:
        if out.is_dir():
            raise UsageError(f"{option}: {out} is a folder, expected a file name")
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UsageError(f"{option}: cannot create the folder {folder} ({_why(e)})") from None
    except ValueError as e:  # a NUL in the name
        raise UsageError(f"{option}: expected a file name, got {str(path)!r} ({e})") from None
    if not folder.is_dir():
        raise UsageError(f"{option}: {folder} is not a folder")
    try:  # a real file, not os.access: root passes os.access on a read-only file system
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".robotnav-check-"):
            pass
    except OSError as e:
        raise UsageError(f"{option}: cannot write into {folder} ({_why(e)})") from None
    if out.exists() and not os.access(out, os.W_OK):
        raise UsageError(f"{option}: cannot overwrite {out} (permission denied)")
    return out


@contextlib.contextmanager
def writing(path: str | os.PathLike[str], option: str) -> Iterator[None]:
    """Around the code that writes ``path``: an OSError becomes one line naming the option."""
    try:
        yield
    except OSError as e:
        raise UsageError(f"{option}: cannot write {path} ({_why(e)})") from None


def write_output(path: str | os.PathLike[str], text: str, option: str) -> pathlib.Path:
    """Write ``text`` to ``path``; a failure is one line naming the option."""
    out = pathlib.Path(path)
    with writing(out, option):
        out.write_text(text)
    return out
