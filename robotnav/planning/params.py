"""Configuration of the global planner (section ``planner``)."""

from __future__ import annotations

import dataclasses
from typing import Literal

from robotnav.configschema import Invalid, param


@dataclasses.dataclass(frozen=True)
class PlannerParams:
    planner: Literal["astar", "improved"] = "improved"
    connectivity: Literal[4, 8] = 8
    smooth: bool = True
    # improved A*: adaptive step size, paper eqs. 3-4
    l_min_m: float = param(0.1, gt=0)
    l_max_m: float = param(0.2, gt=0)
    k1: float = param(1.5, gt=1, lt=2, doc="threat factor of the near zone")
    k2: float = param(0.75, gt=0.5, lt=1, doc="threat factor of the far zone")
    c: float = param(0.5, gt=0, lt=1, doc="self-adjusting constant")
    near_zone_m: float = param(0.3, gt=0)
    far_zone_m: float = param(0.6, gt=0)

    def check(self) -> None:
        if self.l_min_m > self.l_max_m:
            raise Invalid("l_min_m", f"a number <= l_max_m ({self.l_max_m:g})", self.l_min_m)
        if self.far_zone_m <= self.near_zone_m:
            raise Invalid("far_zone_m", f"a number > near_zone_m ({self.near_zone_m:g})", self.far_zone_m)
