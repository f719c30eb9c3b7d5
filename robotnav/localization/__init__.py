"""Localisation: an EKF fusing wheel odometry, the gyro, optionally the magnetometer,
and lidar scan matching against the static map. The control loop uses :class:`Localizer`.

Names are imported on first use, so loading the configuration (``localization.params``) does not
pull in numpy, scipy and the compiled scan-match kernels.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "Estimate": "localizer", "Localizer": "localizer",
    "MagCalibration": "magnetometer",
    "localization_metrics": "metrics",
    "WheelOdometry": "odometry",
    "LocalizationParams": "params", "MagnetometerParams": "params", "ScanMatchParams": "params",
    "LikelihoodField": "scanmatch", "MatchResult": "scanmatch", "ScanMatcher": "scanmatch",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
