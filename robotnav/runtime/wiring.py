"""Everything is built from the configuration here, in one place (ARCHITECTURE.md): the drivers
through the backend registry, and the stack (localisation, perception, planner, DWA, navigator,
safety). Nothing else reads the configuration; everything else takes its collaborators."""

from __future__ import annotations

import dataclasses
import logging
from typing import TYPE_CHECKING, Callable

import numpy as np

from drivers.base import DriverDeps, Imu, Lidar, MotorController, SimWorld
from drivers.registry import registry
from robotnav.config import RobotConfig
from robotnav.control.kinematics import kinematics_for
from robotnav.control.safety import SafetyLayer
from robotnav.core.clock import Clock
from robotnav.core.errors import ConfigError
from robotnav.core.types import Pose2D
from robotnav.navigation.modes import MODES
from robotnav.navigation.navigator import Goal, Navigator
from robotnav.navigation.params import NavMode
from robotnav.runtime.stack import MissionPlan, Stack

if TYPE_CHECKING:
    from robotnav.runtime.lifecycle import Lifecycle

log = logging.getLogger(__name__)


@dataclasses.dataclass
class Drivers:
    lidar: Lidar
    imu: Imu
    motors: MotorController

    def open_all(self) -> None:
        opened: list[Lidar | Imu | MotorController] = []
        try:
            for d in (self.motors, self.imu, self.lidar):
                d.open()
                opened.append(d)
        except Exception:
            for d in reversed(opened):
                d.close()
            raise

    def open_under(self, lc: Lifecycle, stop_motors: Callable[[], object]) -> None:
        """Open motors, imu and lidar, in this order, inside a Lifecycle: each is registered to be
        closed (in the reverse order) before it opens, so a stop half-way through closes it too,
        and once the motors are open ``stop_motors`` is the first thing any stop does."""
        for name in ("motors", "imu", "lidar"):
            driver: Lidar | Imu | MotorController = getattr(self, name)
            lc.closing(driver.close, name)
            driver.open()
            if name == "motors":
                lc.on_stop(stop_motors)

    def close_all(self) -> None:
        """Close in reverse order of opening (lidar, imu, motors last: they stop the robot)."""
        for d in (self.lidar, self.imu, self.motors):
            d.close()


FAMILIES = ("lidar", "imu", "motors")


def driver_deps(cfg: RobotConfig, family: str, clock: Clock, *, world: SimWorld | None = None,
                rng: np.random.Generator | None = None) -> DriverDeps:
    """What a backend of ``family`` is handed besides its Params: the clock, the world (sim
    backends), its random generator, and the limits the rest of the configuration sets for it
    (the safety layer's staleness limits, the robot's wheel-speed limit and encoder resolution)."""
    common = DriverDeps(clock=clock, rng=rng, world=world)
    if family == "imu":
        from robotnav.config import imu_calibration

        return dataclasses.replace(common, imu_calibration=imu_calibration(cfg))
    if family == "lidar":
        return dataclasses.replace(common, stale_after_s=cfg.safety.scan_timeout_s)
    if family == "motors":
        return dataclasses.replace(common, stale_after_s=cfg.safety.wheel_timeout_s,
                                   max_wheel_speed_radps=cfg.limits.max_wheel_speed_radps,
                                   counts_per_rev=cfg.geometry.encoder_counts_per_rev)
    return common


def build_drivers(cfg: RobotConfig, clock: Clock, *, world: SimWorld | None = None,
                  seed: int | None = None) -> Drivers:
    seeds = np.random.SeedSequence(seed if seed is not None else 0).spawn(len(FAMILIES))
    out = {}
    for fam, ss in zip(FAMILIES, seeds, strict=True):
        dc = getattr(cfg.drivers, fam)
        cls = registry(fam).load(dc.backend, source=cfg.source, key=f"drivers.{fam}.backend")
        out[fam] = cls(dc.params, driver_deps(cfg, fam, clock, world=world, rng=np.random.default_rng(ss)))
    return Drivers(lidar=out["lidar"], imu=out["imu"], motors=out["motors"])


def make_plan_fn(cfg: RobotConfig, planner_name: str):
    from robotnav.planning import inflation_radius_m, make_planner, warm_up

    warm_up()  # load the compiled search loops now, not on the first replan
    radius = inflation_radius_m(cfg)

    def plan(grid, start, goal, dynamic_obstacles):
        planner = make_planner(planner_name, grid, cfg.planner, radius)
        return planner.plan(start, goal, dynamic_obstacles=dynamic_obstacles)

    return plan


def build_stack(cfg: RobotConfig, grid, drivers: Drivers, *, initial_pose: Pose2D, t0: float,
                mission: MissionPlan, deterministic: bool, mode: NavMode | None = None) -> Stack:
    from robotnav.control.dwa import DWAController
    from robotnav.localization import Localizer
    from robotnav.perception import Perception

    mode_cls = MODES.get(cfg.navigation.mode if mode is None else mode)
    if mode_cls is None:
        raise ConfigError(cfg.source, "navigation.mode", "one of " + ", ".join(MODES), repr(mode))
    nav_params = dataclasses.replace(cfg.navigation, mode=mode_cls.name)
    period = 1.0 / cfg.loop.rate_hz
    g = cfg.geometry
    kin = kinematics_for(cfg.drive, g.wheel_radius_m, g.lx_m, g.ly_m)
    localizer = Localizer(cfg.localization, kin, grid, initial_pose, t0, g.encoder_counts_per_rev)
    perception = Perception(cfg.perception, grid, g.footprint_radius_m)
    # split scan cycles: a DWA command is held for two loop periods
    dwa = DWAController(cfg.dwa, cfg.limits, kin, g.footprint_radius_m,
                        period * (2 if cfg.loop.split_scan_cycles else 1))
    strategy = mode_cls(nav_params, controller=dwa, limits=cfg.limits, holonomic=kin.holonomic,
                        footprint_radius_m=g.footprint_radius_m)
    plan_fn = make_plan_fn(cfg, strategy.planner) if strategy.planner is not None else None
    navigator = Navigator(nav_params, mode=strategy, plan_fn=plan_fn, static_grid=grid, limits=cfg.limits,
                          footprint_radius_m=g.footprint_radius_m, holonomic=kin.holonomic,
                          deterministic=deterministic)
    safety = SafetyLayer(cfg.limits, g.footprint_radius_m, cfg.safety.stop_margin_m, period, kin.holonomic)
    return Stack(drivers=drivers, localizer=localizer, perception=perception, navigator=navigator,
                 safety=safety, kinematics=kin, mission=mission,
                 scan_timeout_s=cfg.safety.scan_timeout_s, wheel_timeout_s=cfg.safety.wheel_timeout_s,
                 static_grid=grid, split_scan_cycles=cfg.loop.split_scan_cycles,
                 balance_scan_cycles=cfg.loop.balance_scan_cycles)


def build_sim_stack(ctx) -> Stack:
    """The full stack for the simulator's harness (``robotnav sim``): the robot's own wiring, with
    the scenario's start as the initial estimate and deterministic planning latency."""
    goal = Goal(float(ctx.goal_xy[0]), float(ctx.goal_xy[1]), ctx.goal_yaw)
    return build_stack(ctx.config, ctx.map, Drivers(ctx.lidar, ctx.imu, ctx.motors),
                       initial_pose=ctx.start, t0=ctx.clock.now(), mission=MissionPlan((goal,)),
                       deterministic=True, mode=ctx.mode)


def start_global_localisation(stack: Stack, cfg: RobotConfig, grid, now: float, *, threaded: bool) -> None:
    """Make the stack find its pose on ``grid`` before it does anything else (the robot turns in
    place): :meth:`Stack.localise_globally`."""
    from robotnav.runtime.global_localisation import GlobalLocalisation

    stack.localise_globally(GlobalLocalisation(grid, cfg.localization.global_localization,
                                               threaded=threaded, t_start=now))


def build_sim_stack_unknown_pose(ctx) -> Stack:
    """``robotnav sim --unknown-pose``: the stack is not told where the robot starts (its estimate
    starts at the map's origin) and finds itself on the map before it drives."""
    goal = Goal(float(ctx.goal_xy[0]), float(ctx.goal_xy[1]), ctx.goal_yaw)
    o = ctx.map.origin
    stack = build_stack(ctx.config, ctx.map, Drivers(ctx.lidar, ctx.imu, ctx.motors),
                        initial_pose=Pose2D(o.x, o.y, 0.0), t0=ctx.clock.now(), mission=MissionPlan((goal,)),
                        deterministic=True, mode=ctx.mode)
    start_global_localisation(stack, ctx.config, ctx.map, ctx.clock.now(), threaded=False)
    return stack
