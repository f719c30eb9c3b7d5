"""Simulated time driven by the world's physics: the clock the control loop sleeps on.

``WorldClock.sleep_until(t)`` steps the world's physics, one fixed step at a time, up to the
first step at or after ``t``; with a :class:`PacedSimClock` underneath, each step also waits for
the wall clock, so the same code runs the simulator as fast as possible or in real time.
"""

from __future__ import annotations

import math

from robotnav.core.clock import PacedSimClock, SimClock


class WorldClock:
    def __init__(self, world, base: SimClock) -> None:
        self.world = world
        self.base = base
        self.dt_s = world.dt_s
        self._t0 = world.t
        self._n = 0  # physics steps taken

    def now(self) -> float:
        return self.base.now()

    def sleep_until(self, t: float) -> None:
        n_target = math.ceil((t - self._t0) / self.dt_s - 1e-9)
        n0 = self._n
        if n_target <= n0:
            return
        t0, dt, base = self._t0, self.dt_s, self.base.sleep_until

        def before_step(k: int) -> None:  # the clock reads each step's time while it runs
            self._n = n0 + k
            base(t0 + (n0 + k) * dt)

        self.world.advance(n_target - n0, before_step)


def realtime_world_clock(cfg, grid, start):
    """A world with nothing but the map and the robot, and a clock that runs it in real time
    (``robotnav run --config config/sim.yaml``)."""
    import numpy as np

    from robotnav.sim.world import RobotSpec, World

    base = PacedSimClock()
    world = World(grid, RobotSpec.from_config(cfg), start, params=cfg.sim,
                  rng=np.random.default_rng(0), t0=base.now())
    return WorldClock(world, base), world
