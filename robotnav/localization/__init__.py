"""Localisation: an EKF (filterpy) fusing wheel odometry, the gyro, optionally the magnetometer,
and lidar scan matching against the static map. The control loop uses :class:`Localizer`."""

from robotnav.localization.localizer import Estimate, Localizer
from robotnav.localization.magnetometer import MagCalibration
from robotnav.localization.metrics import localization_metrics
from robotnav.localization.odometry import WheelOdometry
from robotnav.localization.params import LocalizationParams, MagnetometerParams, ScanMatchParams
from robotnav.localization.scanmatch import LikelihoodField, MatchResult, ScanMatcher

__all__ = ["Estimate", "Localizer", "LocalizationParams", "LikelihoodField", "MagCalibration",
           "MagnetometerParams", "MatchResult", "ScanMatchParams", "ScanMatcher", "WheelOdometry",
           "localization_metrics"]
