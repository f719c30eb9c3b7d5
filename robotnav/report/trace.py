"""What a plot of a run needs, whoever recorded it (the simulator or an MCAP file).

(Minimal copy of the dataclass h18b defines; the two are to be reconciled on merge.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robotnav.maps.grid import OccupancyGrid


@dataclass
class RunTrace:
    grid: OccupancyGrid | None        # the static map
    truth: np.ndarray                 # (N,4) t_s, x_m, y_m, yaw_rad; shape (0,4) when unknown (real robot)
    estimate: np.ndarray              # (N,4) t_s, x_m, y_m, yaw_rad
    speed_mps: np.ndarray             # (N,) speed at each row of `estimate`
    plans: list[tuple[float, np.ndarray]]    # (t_s, (K,2) xy) first plan and each replan
    people: list[np.ndarray]          # per person/track: (M,3) t_s, x_m, y_m
    scans: list[tuple[float, np.ndarray]]    # (t_s, (B,2) endpoints in the map frame), may be empty
    dwa: list[tuple[float, list[np.ndarray]]]  # (t_s, candidate trajectories (K,2)), may be empty
    start: tuple[float, float, float] | None
    goal: tuple[float, float] | None
    title: str                        # scenario/mode/outcome/key figures
