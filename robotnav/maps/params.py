"""Configuration of how maps are read and inflated (section ``map``)."""

from __future__ import annotations

import dataclasses

from robotnav.core.configschema import param


@dataclasses.dataclass(frozen=True)
class MapParams:
    unknown_is_occupied: bool = True  # unknown cells block planning unless switched off
    inflation_margin_m: float = param(0.05, ge=0, le=2.0, doc="safety margin added to the footprint radius")
    file: str | None = param(None, doc="the map `robotnav serve` loads without --map: a map_server YAML "
                                       "(relative to the config file) or a bundled map's name (lab)")

    def inflation_radius_m(self, footprint_radius_m: float) -> float:
        """Inflation radius used by the planners: footprint radius + ``inflation_margin_m``."""
        return float(footprint_radius_m) + self.inflation_margin_m
