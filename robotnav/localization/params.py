"""Configuration of localisation (section ``localization``)."""

from __future__ import annotations

import dataclasses

from robotnav.configschema import param


@dataclasses.dataclass(frozen=True)
class LocalizationParams:
    scan_matching: bool = True
    use_magnetometer: bool = False  # off indoors; applied only once calibrated
    odom_twist_std: tuple[float, float, float] = param((0.02, 0.02, 0.05), gt=0)
    gyro_z_std_radps: float = param(0.01, gt=0)
