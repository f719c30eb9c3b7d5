"""Configuration of perception (section ``perception``)."""

from __future__ import annotations

import dataclasses

from robotnav.configschema import param


@dataclasses.dataclass(frozen=True)
class PerceptionParams:
    local_size_m: float = param(6.0, gt=0, doc="side of the rolling local obstacle layer")
    local_resolution_m: float = param(0.05, gt=0)
    dynamic_threshold_m: float = param(0.15, gt=0, doc="points farther than this from the map are unexplained")
