"""Perception: scan → points, the local obstacle layer and costmap, dynamic-obstacle tracking.

The navigator uses :class:`Perception` (one ``update`` per scan; ``costmap()``,
``costmap_field()``, ``moving_tracks(t)``); the simulator scores runs with :func:`score_tracks`.
Names are imported on first use, so loading the configuration (``perception.params``) does not
pull in numpy and scipy.optimize.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Cluster": "clusters", "find_clusters": "clusters",
    "LocalLayer": "local_layer",
    "PerceptionParams": "params",
    "Perception": "perception", "PerceptionOutput": "perception",
    "ScanPoints": "scan_points", "reference_time": "scan_points", "scan_to_points": "scan_points",
    "score_tracks": "scoring",
    "Track": "tracking", "Tracker": "tracking",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
