"""Mission files for ``robotnav run --mission FILE``:

```yaml
map: maps/lab.yaml                 # relative to this file
initial_pose: [0.5, 0.5, 0.0]      # optional; --initial-pose overrides
waypoints:                         # x, y (m) and an optional yaw (rad)
  - [6.5, 1.0]
  - [6.5, 8.5, 1.57]
loop: false                        # true: patrol until stopped
```
"""

from __future__ import annotations

import dataclasses
import pathlib

from robotnav.core.configschema import Invalid, load_file, param

MAX_COORD_M = 1e4  # beyond any map the loader accepts
MAX_WAYPOINTS = 10_000


@dataclasses.dataclass(frozen=True)
class MissionFile:
    map: pathlib.Path
    waypoints: tuple[tuple[float, ...], ...] = param(ge=-MAX_COORD_M, le=MAX_COORD_M, max_items=MAX_WAYPOINTS)
    initial_pose: tuple[float, float, float] | None = param(None, ge=-MAX_COORD_M, le=MAX_COORD_M)
    loop: bool = False
    xy_goal_tolerance_m: float | None = param(None, gt=0, le=5.0)

    def check(self) -> None:
        if not self.waypoints:
            raise Invalid("waypoints", "at least one waypoint [x, y] or [x, y, yaw]", "an empty list")
        for i, w in enumerate(self.waypoints):
            if len(w) not in (2, 3):
                raise Invalid(f"waypoints[{i}]", "[x, y] or [x, y, yaw]", list(w))


def load_mission(path) -> MissionFile:
    return load_file(MissionFile, path)
