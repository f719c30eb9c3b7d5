"""Localisation figures from per-cycle (estimate, truth) pairs: a pure function for the simulator."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from robotnav.core.types import Pose2D, wrap_angle


def _as_pose(p) -> Pose2D:
    return p.pose if hasattr(p, "pose") else p


def localization_metrics(estimates: Sequence, truths: Sequence[Pose2D]) -> dict:
    """``loc_rmse_m``, ``loc_yaw_rmse_rad``, ``loc_final_error_m`` (and the worst position error).

    ``estimates`` holds Pose2D or anything with a ``.pose`` (an Estimate), one per cycle, paired
    with ``truths``. Empty input gives NaN figures.
    """
    if len(estimates) != len(truths):
        raise ValueError(f"{len(estimates)} estimates but {len(truths)} truths")
    if not len(truths):
        nan = float("nan")
        return {"loc_rmse_m": nan, "loc_yaw_rmse_rad": nan, "loc_final_error_m": nan, "loc_max_error_m": nan}
    e = np.array([_as_pose(p).as_array() for p in estimates])
    g = np.array([p.as_array() for p in truths])
    pos = np.hypot(e[:, 0] - g[:, 0], e[:, 1] - g[:, 1])
    yaw = wrap_angle(e[:, 2] - g[:, 2])
    return {
        "loc_rmse_m": float(math.sqrt(np.mean(pos ** 2))),
        "loc_yaw_rmse_rad": float(math.sqrt(np.mean(yaw ** 2))),
        "loc_final_error_m": float(pos[-1]),
        "loc_max_error_m": float(pos.max()),
    }
