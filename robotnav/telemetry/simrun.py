"""Telemetry for ``robotnav sim``: the harness's stack factory with taps, and the world's truth."""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import numpy as np

from robotnav.core.types import Pose2D
from robotnav.telemetry.options import TelemetryOptions
from robotnav.telemetry.recorder import Telemetry
from robotnav.telemetry.session import TappedStack, run_meta
from robotnav.telemetry.taps import CycleTap, ImuTap, LidarTap, MotorsTap


def world_truth(world: Any) -> Callable[[bool], tuple[Pose2D, np.ndarray | None]]:
    """``truth(obstacles)``: the true pose, and the (M, 5) obstacles when asked for (working them
    out is most of the cost, and they are recorded at a lower rate than the pose)."""
    radii = np.array([o.extent_m for o in world.obstacles.obstacles], dtype=float)

    def truth(obstacles: bool) -> tuple[Pose2D, np.ndarray | None]:
        if not obstacles:
            return world.pose, None
        st = np.asarray(world.obstacle_states(), dtype=float).reshape(-1, 4)
        return world.pose, np.column_stack([st, radii[:len(st)]])

    return truth


def sim_telemetry(opts: TelemetryOptions, mission: Any, scenario: Any, mode: str) -> tuple[Callable, Telemetry]:
    """(stack factory for ``Mission.run``, the telemetry it feeds; started when the stack is built)."""
    from robotnav.runtime.wiring import build_sim_stack

    holder: dict[str, Telemetry] = {}
    tel = Telemetry(opts, meta={}, now=mission.clock.now, grid=scenario.map, truth=world_truth(mission.world))

    def factory(ctx: Any) -> TappedStack:
        tap = CycleTap()
        tctx = dataclasses.replace(ctx, lidar=LidarTap(ctx.lidar, tap), imu=ImuTap(ctx.imu, tap),
                                   motors=MotorsTap(ctx.motors, tap))
        stack = build_sim_stack(tctx)
        goals = stack.mission.goals
        tel.meta = run_meta(cfg=ctx.config, grid=ctx.map, initial_pose=ctx.start, t0=ctx.clock.now(),
                            goals=goals, loop=False, mode=ctx.mode, deterministic=True, command="sim",
                            extra={"scenario": scenario.name, "seed": mission.seed})
        tel.start()
        holder["t"] = tel
        return TappedStack(stack, tel, tap, loop_getter=lambda: getattr(mission, "loop", None))

    return factory, tel
