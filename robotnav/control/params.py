"""Configuration of the local controller (section ``dwa``).

Default sample counts: 9 x 7 x 9 = 567 candidates (mecanum; 9 x 9 = 81 for a differential
drive), 20 steps of 75 ms over 1.5 s. The window spans only +/- a*dt (0.05 m/s, 0.15 rad/s at
20 Hz), so 9 samples already resolve it to 12.5 mm/s and 0.04 rad/s; more buy little. One cycle
at these counts measured 0.8-1.2 ms on the 2-core development machine under load (per-cycle
overhead dominates; 2145 candidates take 1.8-2.4 ms), so about 10 ms on a Raspberry Pi 3B+
(roughly 10x slower): a fifth of the 50 ms period of the 20 Hz loop, leaving the rest for
perception, localisation and the safety layer.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from robotnav.core.configschema import Invalid, param

# What one control cycle may cost. Rollout points (candidates x steps) set the time and memory
# of a cycle: the default 567 x 20 = 11 340 take ~1 ms on the development machine, ~10 ms on the
# Pi; 100 000 (~9x) fill about half of a 10 Hz period there. (The check holds for a mecanum drive;
# a differential drive ignores samples_vy and costs less.)
MAX_STEPS = 400
MAX_CANDIDATES = 50_000
MAX_ROLLOUT_POINTS = 100_000
DEFAULT_ROLLOUT_POINTS = 9 * 7 * 9 * 20


@dataclasses.dataclass(frozen=True)
class DWAParams:
    sim_time_s: float = param(1.5, ge=0.1, le=10.0, doc="rollout horizon")
    sim_dt_s: float = param(0.075, ge=0.005, le=1.0, doc="rollout time step")
    samples_vx: int = param(9, ge=1, le=101, doc="samples of vx (of v for a differential drive)")
    samples_vy: int = param(7, ge=1, le=101, doc="samples of vy (ignored by a differential drive)")
    samples_wz: int = param(9, ge=1, le=101)
    # evaluation weights, paper eq. 13 (alpha, beta, delta, gamma) and smoothing coefficient sigma
    alpha_head: float = param(0.7, ge=0, le=1000)
    beta_stob: float = param(0.7, ge=0, le=1000)
    delta_dyob: float = param(0.1, ge=0, le=1000)
    gamma_velo: float = param(0.1, ge=0, le=1000)
    sigma: float = param(1.0, gt=0, le=1000)
    epsilon_smooth: float = param(0.0, ge=0, le=1000, doc="weight of the term that penalises the change of "
                                  "direction from the previous command (0: the paper's eq. 13 as written)")
    # shaping of the terms
    stob_cap_m: float = param(0.3, gt=0, le=5.0, doc="static clearance beyond this (past the footprint) scores the same")
    dyob_cap_m: float = param(1.5, gt=0, le=20.0, doc="dynamic clearance beyond this scores the same")
    yaw_weight: float = param(0.3, ge=0, le=1,
                              doc="holonomic: share of head given to the heading (see yaw_mode)")
    yaw_mode: Literal["hold", "face_goal"] = "hold"
    face_goal_min_dist_m: float = param(0.5, ge=0, le=10.0, doc="face_goal: nearer than this, hold the heading")
    goal_radius_m: float = param(0.05, gt=0, le=5.0, doc="a rollout ending this close to the local goal has head 0")
    local_resolution_m: float = param(0.05, ge=0.005, le=0.5,
                                      doc="scan raster cell when no static field gives the lattice")

    @property
    def n_steps(self) -> int:
        """Rollout steps: t = dt, 2 dt, ..., n dt with n dt ~= sim_time_s."""
        return max(1, int(round(self.sim_time_s / self.sim_dt_s)))

    def check(self) -> None:
        if self.sim_dt_s > self.sim_time_s:
            raise Invalid("sim_dt_s", f"a number <= sim_time_s ({self.sim_time_s:g})", self.sim_dt_s)
        if self.n_steps > MAX_STEPS:
            raise Invalid("sim_dt_s", f"a number >= sim_time_s / {MAX_STEPS} ({self.sim_time_s / MAX_STEPS:g})",
                          self.sim_dt_s)
        n = self.samples_vx * self.samples_vy * self.samples_wz
        if n > MAX_CANDIDATES:
            raise Invalid("samples_vx", f"samples_vx * samples_vy * samples_wz <= {MAX_CANDIDATES}",
                          f"{self.samples_vx} x {self.samples_vy} x {self.samples_wz} = {n}")
        points = n * self.n_steps
        if points > MAX_ROLLOUT_POINTS:
            raise Invalid("samples_vx", f"candidates x steps <= {MAX_ROLLOUT_POINTS} rollout points a cycle "
                          f"(the default {DEFAULT_ROLLOUT_POINTS} take ~1 ms here, ~10 ms on the Pi)",
                          f"{self.samples_vx} x {self.samples_vy} x {self.samples_wz} x {self.n_steps} steps = "
                          f"{points}, ~{points / DEFAULT_ROLLOUT_POINTS:.0f}x the default's time and memory")
        if self.alpha_head + self.beta_stob + self.delta_dyob + self.gamma_velo <= 0:
            raise Invalid("alpha_head", "at least one of alpha_head, beta_stob, delta_dyob, gamma_velo > 0",
                          self.alpha_head)
