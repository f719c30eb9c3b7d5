"""Configuration of the global planner (section ``planner``)."""

from __future__ import annotations

import dataclasses
from typing import Literal

from robotnav.core.configschema import Invalid, param


@dataclasses.dataclass(frozen=True)
class PlannerParams:
    planner: Literal["astar", "improved"] = "improved"
    connectivity: Literal[4, 8] = 8
    smooth: bool = True
    # improved A*: adaptive step size, paper eqs. 3-4
    # steps below a centimetre make the search finer than any map cell worth planning on
    l_min_m: float = param(0.1, ge=0.01, le=5.0)
    l_max_m: float = param(0.2, ge=0.01, le=10.0)
    headings: Literal[8, 16, 32] = 16  # improved A*: evenly spaced step headings (+ the one at the goal)
    k1: float = param(1.5, gt=1, lt=2, doc="threat factor of the near zone")
    k2: float = param(0.75, gt=0.5, lt=1, doc="threat factor of the far zone")
    c: float = param(0.5, gt=0, lt=1, doc="self-adjusting constant")
    near_zone_m: float = param(0.3, gt=0, le=20.0)
    far_zone_m: float = param(0.6, gt=0, le=50.0)
    # key points and cubic Bezier smoothing (eq. 5)
    corner_merge_m: float = param(0.8, ge=0, le=20.0, doc="merge same-way key points closer than this (0: off)")
    max_cut_m: float = param(0.8, gt=0, le=20.0, doc="a Bezier corner starts at most this far before its key point")
    handle_ratio: float = param(0.5, gt=0, lt=1,
                                doc="inner control points at (1 - handle_ratio) * cut from the corner")
    # a 100 m path at 5 mm is 20 000 points; at 1 nm it would be 10^11
    path_spacing_m: float = param(0.05, ge=0.005, le=1.0, doc="spacing of the output path's points")
    # metrics
    turn_threshold_rad: float = param(0.1745, gt=0, lt=3.1416,
                                      doc="a key-point heading change above this is a turning point")

    def check(self) -> None:
        if self.l_min_m > self.l_max_m:
            raise Invalid("l_min_m", f"a number <= l_max_m ({self.l_max_m:g})", self.l_min_m)
        if self.far_zone_m <= self.near_zone_m:
            raise Invalid("far_zone_m", f"a number > near_zone_m ({self.near_zone_m:g})", self.far_zone_m)
