"""Mission harness: builds the world and the simulated drivers, then runs a stack against them.

The harness owns the simulated clock. It steps the physics at ``sim.physics_rate_hz`` and calls
``stack.cycle()`` once per control period (``loop.rate_hz``), on the physics step grid. The
stack reads the drivers itself and commands the motors; it is built by a factory from a
:class:`StackContext`, which holds what a robot knows (config, the map, the start pose, the goal,
the clock, the drivers) and nothing of the world's truth.

A stack provides ``cycle()`` and a ``finished`` attribute (the mission ends when it is true or at
the scenario's time limit); optionally ``planned_path`` (a Path, for plots) and
``estimated_pose`` (a Pose2D, scored against truth).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable

import numpy as np

from drivers.base import Imu, Lidar, MotorController
from drivers.registry import BackendClass
from robotnav.core.clock import PacedSimClock, SimClock
from robotnav.core.types import Pose2D
from robotnav.maps.grid import OccupancyGrid
from robotnav.navigation.params import NavMode
from robotnav.runtime.loop import ControlLoop
from robotnav.runtime.wiring import driver_deps
from robotnav.sim.params import SimParams
from robotnav.sim.realtime import WorldClock
from robotnav.sim.recorder import Recorder
from robotnav.sim.scenario import Scenario
from robotnav.sim.world import RobotSpec, World

DEFAULT_GOAL_TOLERANCE_M = 0.15

# figures measured on the wall clock: the only ones that differ between two runs of one seed
WALL_CLOCK_KEYS = ("wall_s", "cycle_ms_p50", "cycle_ms_p99", "cycle_ms_max", "overruns", "stage_ms")


@dataclasses.dataclass(frozen=True)
class StackContext:
    """What the stack may use: no world, no true pose."""

    config: Any
    map: OccupancyGrid
    start: Pose2D
    goal_xy: tuple[float, float]
    goal_yaw: float | None
    clock: SimClock
    lidar: Lidar
    imu: Imu
    motors: MotorController
    mode: NavMode = "hybrid"


def _sim_params(config) -> SimParams:
    return getattr(config, "sim", None) or SimParams()


def _drivers_config(config):
    """(family, backend class, params) for the three sim drivers; other backends are refused."""
    from drivers.registry import registry
    from robotnav.core.errors import ConfigError

    out: dict[str, tuple[BackendClass, Any]] = {}
    for fam in ("lidar", "imu", "motors"):
        d = getattr(config.drivers, fam)
        if d.backend != "sim":
            raise ConfigError(config.source or "<config>", f"drivers.{fam}.backend",
                              "sim (robotnav sim runs the simulated drivers)", repr(d.backend))
        out[fam] = (registry(fam).load("sim"), d.params)
    return out


class Mission:
    """One simulated run: world, drivers, clock and recorder, for a scenario and a seed."""

    def __init__(self, config, scenario: Scenario, seed: int | None = None,
                 realtime: bool = False, goal_tolerance_m: float = DEFAULT_GOAL_TOLERANCE_M,
                 history_cycles: int | None = None, frames: int = 0) -> None:
        """``frames`` > 0: also keep up to that many animation frames (scan, DWA candidates)."""
        self.config = config
        self.scenario = scenario
        self.seed = scenario.seed if seed is None else int(seed)
        params = _sim_params(config)
        self.clock = PacedSimClock() if realtime else SimClock()
        world_rng, lidar_rng, imu_rng, motor_rng = (
            np.random.default_rng(s) for s in np.random.SeedSequence(self.seed).spawn(4))
        self.world = World(scenario.map, RobotSpec.from_config(config), scenario.start,
                           static_additions=list(scenario.static_additions),
                           obstacles=list(scenario.obstacles), params=params, rng=world_rng,
                           t0=self.clock.now())
        drv = _drivers_config(config)
        rngs = {"lidar": lidar_rng, "imu": imu_rng, "motors": motor_rng}
        made = {fam: cls(params, driver_deps(config, fam, self.clock, world=self.world, rng=rngs[fam]))
                for fam, (cls, params) in drv.items()}
        self.lidar: Lidar = made["lidar"]
        self.imu: Imu = made["imu"]
        self.motors: MotorController = made["motors"]
        # by default history for the whole time limit: a scenario's figures cover all of it
        if history_cycles is None:
            history_cycles = math.ceil(scenario.time_limit_s * config.loop.rate_hz) + 2
        self.recorder = Recorder(self.world, scenario.goal_xy, goal_tolerance_m, capacity=history_cycles,
                                 frames=frames)
        self.dt_s = 1.0 / params.physics_rate_hz
        self.period_s = 1.0 / config.loop.rate_hz
        self.stack = None
        self.world_clock = WorldClock(self.world, self.clock)

    def context(self, mode: NavMode = "hybrid") -> StackContext:
        s = self.scenario
        return StackContext(self.config, s.map, s.start, s.goal_xy, s.goal_yaw, self.clock,
                            self.lidar, self.imu, self.motors, mode)

    def run(self, stack_factory: Callable[[StackContext], Any], mode: NavMode = "hybrid",
            progress: Callable[[Mission], None] | None = None,
            progress_every_s: float = 0.5) -> dict:
        """Run to the stack's finish or the time limit; return the metrics (JSON-ready).

        The stack runs inside the same fixed-rate ControlLoop as on the robot; its clock's
        ``sleep_until`` steps the physics up to each deadline, so the run is deterministic and as
        fast as the CPU allows."""
        wall0 = time.perf_counter()
        limit = self.world.t + self.scenario.time_limit_s
        for drv in (self.motors, self.imu, self.lidar):
            drv.open()
        try:
            self.stack = stack = stack_factory(self.context(mode))
            body = _MissionBody(self, stack, limit, progress, progress_every_s)
            self.loop = ControlLoop(self.world_clock, body, self.config.loop.rate_hz, freeze_gc=True)
            report = self.loop.run()
        finally:
            close = getattr(self.stack, "close", None)
            if close is not None:
                close()
            for drv in (self.lidar, self.imu, self.motors):
                drv.close()
        wall_s = time.perf_counter() - wall0
        out = {"scenario": self.scenario.name, "seed": self.seed, "mode": mode}
        # reached = the stack says so (when it reports an outcome) and the truth agrees
        self.recorder.stack_outcome = getattr(self.stack, "outcome", None)
        out.update(self.recorder.result())
        out["stack_finished"] = bool(getattr(self.stack, "finished", False))
        out["stack_outcome"] = str(getattr(self.stack, "outcome", ""))
        out["physics_steps"] = self.world.steps
        out["control_cycles"] = self.recorder.cycles
        out["cycle_ms_p50"] = round(report.cycle_ms_p50, 4)
        out["cycle_ms_p99"] = round(report.cycle_ms_p99, 4)
        out["cycle_ms_max"] = round(report.cycle_ms_max, 4)
        out["overruns"] = report.overruns
        out["stage_ms"] = {k: {q: round(v, 4) for q, v in d.items()} for k, d in report.stage_ms.items()}
        extra = getattr(self.stack, "figures", None)
        if extra is not None:
            out.update(extra())
        out["wall_s"] = round(wall_s, 4)  # the mission itself, not the scoring afterwards
        return out

    def distance_to_goal(self) -> float:
        p = self.world.pose
        return math.hypot(p.x - self.scenario.goal_xy[0], p.y - self.scenario.goal_xy[1])

    def speed_mps(self) -> float:
        vx, vy, _ = self.world.body_twist
        return math.hypot(vx, vy)


class _MissionBody:
    """One loop cycle: the stack's cycle, then the ground-truth recorder and the progress line."""

    def __init__(self, mission: Mission, stack, limit: float, progress, every_s: float) -> None:
        self.m, self.stack, self.limit = mission, stack, limit
        self.progress, self.every_s = progress, every_s
        self._next_progress = -math.inf

    def cycle(self, now: float, stages) -> bool:
        wait = getattr(self.stack, "wait_for_workers", None)
        if wait is not None:
            with stages("worker_wait"):  # the simulator's wait, not the stack's cycle
                wait(now)
        keep = self.stack.cycle(now, stages)
        with stages("recorder"):
            self.m.recorder.on_cycle(now, self.stack)
        if self.progress is not None and now >= self._next_progress:
            self.progress(self.m)
            self._next_progress = now + self.every_s
        return keep is not False and not getattr(self.stack, "finished", False) and now < self.limit - 1e-9
