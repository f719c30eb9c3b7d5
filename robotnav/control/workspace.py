"""Reusable scratch arrays for the controller's hot path.

A DWA cycle works on a dozen (T, K) and (T, M, K) arrays of a few hundred kB each. Allocating
them afresh every cycle costs more than the arithmetic: the C allocator hands arrays this large
back to the operating system when they are freed, so every new one is first touched page by page.
A :class:`Workspace` keeps one buffer per name and hands out views of it. It belongs to one
controller and is not shared between threads; nothing that a result exposes aliases it.
"""

from __future__ import annotations

import math

import numpy as np


class Workspace:
    def __init__(self) -> None:
        self._bufs: dict[tuple[str, str], np.ndarray] = {}
        self._views: dict[tuple, np.ndarray] = {}

    def get(self, name: str, shape: tuple[int, ...], dtype=np.float32) -> np.ndarray:
        """An uninitialised array of ``shape`` backed by buffer ``name`` (grown when too small)."""
        vkey = (name, shape, dtype)
        view = self._views.get(vkey)
        if view is not None:
            return view
        n = math.prod(shape)
        key = (name, np.dtype(dtype).str)
        buf = self._bufs.get(key)
        if buf is None or buf.size < n:
            buf = np.empty(max(n, 1), dtype=dtype)
            self._bufs[key] = buf
            self._views = {k: v for k, v in self._views.items() if k[0] != name}  # views of the old buffer
        view = buf[:n].reshape(shape)
        if len(self._views) > 256:  # shapes change with the window; keep the cache small
            self._views.clear()
        self._views[vkey] = view
        return view


def scratch(work: Workspace | None):
    """``work.get``, or plain allocation when no workspace is given."""
    if work is not None:
        return work.get
    return lambda name, shape, dtype=np.float32: np.empty(shape, dtype=dtype)
