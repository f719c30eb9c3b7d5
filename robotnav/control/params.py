"""Configuration of the local controller (section ``dwa``)."""

from __future__ import annotations

import dataclasses

from robotnav.configschema import Invalid, param


@dataclasses.dataclass(frozen=True)
class DWAParams:
    sim_time_s: float = param(1.5, gt=0)
    sim_dt_s: float = param(0.075, gt=0)
    samples_vx: int = param(9, ge=1)
    samples_vy: int = param(7, ge=1)
    samples_wz: int = param(9, ge=1)
    # evaluation weights, paper eq. 13 (alpha, beta, delta, gamma) and smoothing coefficient sigma
    alpha_head: float = param(0.7, ge=0)
    beta_stob: float = param(0.7, ge=0)
    delta_dyob: float = param(0.1, ge=0)
    gamma_velo: float = param(0.1, ge=0)
    sigma: float = param(1.0, gt=0)

    def check(self) -> None:
        if self.sim_dt_s > self.sim_time_s:
            raise Invalid("sim_dt_s", f"a number <= sim_time_s ({self.sim_time_s:g})", self.sim_dt_s)
