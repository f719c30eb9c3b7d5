"""Every backend is handed one DriverDeps: the limits the rest of the configuration sets (the
safety layer's staleness timeouts, the wheel-speed limit) reach the drivers the robot and the
simulator build, instead of each backend's own default."""

import pathlib

import numpy as np
import pytest

from drivers.base import DriverDeps
from drivers.lidar.sim import SimLidar
from robotnav.config import load_config
from robotnav.core.clock import SimClock
from robotnav.core.types import Pose2D
from robotnav.runtime.sim_harness import Mission
from robotnav.runtime.wiring import build_drivers
from robotnav.sim.scenario import load_scenario
from robotnav.sim.world import RobotSpec, World

ROOT = pathlib.Path(__file__).resolve().parents[1]
# far from the backends' defaults (sim lidar 0.5 s, sim motors 0.2 s)
TIMEOUTS = "\nsafety:\n  scan_timeout_s: 2.0\n  wheel_timeout_s: 1.5\n"


def _config(tmp_path, extra=TIMEOUTS):
    p = tmp_path / "robot.yaml"
    p.write_text((ROOT / "config/sim.yaml").read_text() + extra)
    return load_config(p)


def _from_build_drivers(cfg, tmp_path):
    clock = SimClock()
    scen = _scenario(cfg, tmp_path)
    world = World(scen.map, RobotSpec.from_config(cfg), scen.start, params=cfg.sim,
                  rng=np.random.default_rng(0), t0=clock.now())
    d = build_drivers(cfg, clock, world=world, seed=0)
    return clock, world, d.lidar, d.motors


def _from_mission(cfg, tmp_path):
    m = Mission(cfg, _scenario(cfg, tmp_path))
    return m.clock, m.world, m.lidar, m.motors


def _scenario(cfg, tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text(f"map: {ROOT / 'config/maps/lab.yaml'}\nstart: [1.0, 1.0, 0.0]\ngoal: [6.0, 1.6]\n"
                 "time_limit_s: 10\nseed: 3\n")
    return load_scenario(p, cfg.geometry.footprint_radius_m)


@pytest.mark.parametrize("build", [_from_build_drivers, _from_mission], ids=["build_drivers", "mission"])
def test_the_safety_timeouts_set_when_the_simulated_drivers_go_stale(tmp_path, build):
    cfg = _config(tmp_path)
    clock, world, lidar, motors = build(cfg, tmp_path)
    lidar.open()
    motors.open()
    try:
        for _ in range(int(round(0.3 / world.dt_s))):  # three revolutions, 15 wheel reports
            clock.sleep_until(world.t + world.dt_s)
            world.step()
        assert lidar.latest_scan() is not None and motors.latest_state() is not None
        assert lidar.health().ok and motors.link_health().ok
        clock.advance(1.2)  # silence (no physics steps): past the defaults, within the config's
        h_lidar, h_motors = lidar.health(), motors.link_health()
        assert h_lidar.ok and not h_lidar.stale, h_lidar.status
        assert h_motors.ok and not h_motors.stale, h_motors.status
        clock.advance(1.0)  # 2.2 s of silence: past both
        assert lidar.health().stale and "limit 2 s" in lidar.health().status
        assert motors.link_health().stale and "limit 1.5 s" in motors.link_health().status
    finally:
        lidar.close()
        motors.close()


def test_a_simulated_backend_without_a_world_says_so():
    with pytest.raises(ValueError, match="simulated lidar needs the simulated world"):
        SimLidar(SimLidar.Params(), DriverDeps(SimClock()))


def test_without_a_limit_a_backend_keeps_its_own():
    clock = SimClock()
    world = World(_grid(), RobotSpec(0.18, "mecanum", 0.0485, 0.095, 0.105, 30.0, 1320), Pose2D(1.0, 1.0, 0.0),
                  rng=np.random.default_rng(0))
    lidar = SimLidar(SimLidar.Params(stale_after_s=0.7), DriverDeps(clock, world=world))
    with lidar:
        for _ in range(int(round(0.3 / world.dt_s))):
            clock.sleep_until(world.t + world.dt_s)
            world.step()
        assert lidar.health().ok
        clock.advance(0.8)
        assert lidar.health().stale and "limit 0.7 s" in lidar.health().status


def _grid():
    from robotnav.maps.io import load_map

    return load_map(ROOT / "config/maps/lab.yaml")


def test_the_robot_geometry_and_limits_reach_the_mock_motors(tmp_path):
    """The mock MCU counts with the robot's encoder resolution (the localiser turns counts into
    wheel angles with it) and clips at the robot's wheel-speed limit."""
    p = tmp_path / "robot.yaml"
    p.write_text((ROOT / "tests/data/mock.yaml").read_text().replace("max_wheel_speed_radps: 30.0",
                                                                     "max_wheel_speed_radps: 12.0"))
    cfg = load_config(p)
    clock = SimClock()
    motors = build_drivers(cfg, clock).motors
    with motors:
        motors.command([2 * np.pi, 2 * np.pi, 40.0, 0.0])  # over the limit: scaled together
        clock.advance(0.1)
        state = motors.latest_state()
    assert state is not None
    np.testing.assert_allclose(state.wheel_speeds_radps, [2 * np.pi * 12 / 40, 2 * np.pi * 12 / 40, 12.0, 0.0])
    turns = 0.1 * state.wheel_speeds_radps[2] / (2 * np.pi)
    assert state.encoder_counts[2] == int(np.floor(turns * cfg.geometry.encoder_counts_per_rev))
