"""What a run did, in the map frame, as plain arrays: the input of the plot and the animation.

A :class:`RunTrace` is built from a finished simulated mission (:func:`trace_from_mission`) or
from a recorded MCAP file (``robotnav report``). Times are seconds on the run's clock; poses are
``t_s, x_m, y_m, yaw_rad`` rows. Everything is bounded by whoever builds it: the plot never
needs more than the per-cycle poses, a capped plan history and the people's tracks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robotnav.maps.grid import OccupancyGrid


@dataclass
class RunTrace:
    grid: OccupancyGrid | None        # the static map (robotnav.maps.grid.OccupancyGrid)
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
