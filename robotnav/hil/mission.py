"""One hardware-in-the-loop mission: the scenario's world behind the emulators, the robot's own
backends opened on them, and the same stack in the same ControlLoop, on the real clock.

Wiring, in order: the world (the scenario's, the simulator's physics) behind a :class:`LiveWorld`;
the RPLidar emulator on a pseudo-terminal serving :class:`LidarFeed`; the MCU emulator running
:class:`WorldFirmware` on a pseudo-terminal (``mcu_serial``) or on python-can's in-process virtual
bus (``mcu_can``); the fake SMBus serving :class:`ImuFeed`. The robot's configuration gets the
devices' paths (:func:`robotnav.hil.config.hil_config`); the backends are picked from it by name
through the registry, exactly as ``robotnav run`` does; the stack is built by the same factory as
``robotnav sim``'s; faults (if any) are applied from their own thread; the recorder scores the
run against the world's truth.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import logging
import math
import os
import time
from typing import Any, Callable

import numpy as np

from drivers.base import Imu, Lidar, MotorController
from drivers.imu.fake_smbus import FakeMpu9250
from drivers.lidar.emulator import RPLidarEmulator
from drivers.motors.emulator import BoardConfig, CanEmulator, SerialEmulator
from drivers.registry import registry
from robotnav.core.types import ZERO_TWIST
from robotnav.hil.clock import MissionClock
from robotnav.hil.config import hil_config, motors_backend, samples_per_revolution
from robotnav.hil.faults import Devices, FaultObserver, FaultPlan, FaultRunner
from robotnav.hil.live_world import ImuFeed, LidarFeed, LiveWorld, WorldFirmware
from robotnav.navigation.params import NavMode
from robotnav.runtime.loop import ControlLoop
from robotnav.runtime.sim_harness import DEFAULT_GOAL_TOLERANCE_M, StackContext
from robotnav.runtime.wiring import Drivers, driver_deps
from robotnav.sim.recorder import Recorder
from robotnav.sim.scenario import Scenario
from robotnav.sim.world import RobotSpec, World

log = logging.getLogger(__name__)

#: the emulated RPLidar (an A1: motor by DTR, 115200 baud)
LIDAR_MODEL = 0x18
ROTATION_HZ = 10.0
STANDARD_SPS = 2000.0
EXPRESS_SPS = 4000.0
LIDAR_TICK_S = 0.01  # the emulator's serving period: samples still carry their own times

#: how much later than its staleness timeout (plus one cycle) the stack may notice a fault: the
#: scheduling jitter of a loaded two-core machine running the emulators beside the stack
NOTICE_SLACK_S = 0.3

_can_channels = itertools.count()


def _can_channel() -> str:
    return f"robotnav-hil-{os.getpid()}-{next(_can_channels)}"


class HilMission:
    """A scenario run through the emulators. ``link``: the MCU's link (config, serial, can);
    ``can_interface``: python-can's ``virtual`` (in-process), or ``socketcan`` on ``can_channel``
    (a vcan interface)."""

    def __init__(self, config, scenario: Scenario, seed: int | None = None, *,
                 faults: FaultPlan | None = None, link: str = "config", can_interface: str = "virtual",
                 can_channel: str = "", goal_tolerance_m: float = DEFAULT_GOAL_TOLERANCE_M) -> None:
        self.config = config
        self.scenario = scenario
        self.seed = scenario.seed if seed is None else int(seed)
        self.faults = faults or FaultPlan()
        self.link = link
        self.motors_backend = motors_backend(config, link)
        self.can_interface = can_interface
        self.can_channel = can_channel or (_can_channel() if can_interface == "virtual" else "vcan0")
        self.goal_tolerance_m = goal_tolerance_m
        lp = config.drivers.lidar.params
        self.scan_mode = lp.scan_mode
        self.beams_per_revolution = samples_per_revolution(lp.scan_mode, ROTATION_HZ, STANDARD_SPS, EXPRESS_SPS)
        self.clock = MissionClock()
        self.live: LiveWorld | None = None
        self.stack: Any = None

    # ------------------------------------------------------------------------------------------
    def run(self, stack_factory: Callable[[StackContext], Any], mode: NavMode = "hybrid",
            progress: Callable[[HilMission], None] | None = None, progress_every_s: float = 0.5) -> dict:
        """Run to the stack's finish or the scenario's time limit (real time); the metrics."""
        cfg, s = self.config, self.scenario
        wall0 = time.perf_counter()
        _warm_up()
        world_rng, lidar_rng, imu_rng, motor_rng, feed_rng = (
            np.random.default_rng(x) for x in np.random.SeedSequence(self.seed).spawn(5))
        world = World(s.map, RobotSpec.from_config(cfg), s.start, static_additions=list(s.static_additions),
                      obstacles=list(s.obstacles), params=cfg.sim, rng=world_rng, t0=self.clock.now())
        self.world = world
        self.live = live = LiveWorld(world, self.clock)
        history = math.ceil(s.time_limit_s * cfg.loop.rate_hz) + 2
        self.recorder = Recorder(world, s.goal_xy, self.goal_tolerance_m, capacity=history)
        with contextlib.ExitStack() as es:
            devices = self._start_devices(es, live, feed_rng)
            hcfg = self.hil_config = hil_config(cfg, lidar_port=devices.lidar_emu.path,
                                                motors_port=getattr(devices.mcu_emu, "path", ""),
                                                can_channel=self.can_channel, link=self.link)
            if self.motors_backend == "mcu_can" and self.can_interface != "virtual":
                hcfg = self.hil_config = _with_can_interface(hcfg, self.can_interface)
            drivers = self._make_drivers(hcfg, devices.smbus, {"lidar": lidar_rng, "imu": imu_rng,
                                                               "motors": motor_rng})
            self.lidar, self.imu, self.motors = drivers.lidar, drivers.imu, drivers.motors
            es.callback(drivers.close_all)
            t_open = self.clock.now()
            drivers.open_all()
            self.open_s = self.clock.now() - t_open
            # built once the devices answer, as on the robot (and as robotnav sim does): the
            # localiser's clock starts now; its warm-up is not mission time
            ctx = StackContext(hcfg, s.map, s.start, s.goal_xy, s.goal_yaw, self.clock,  # type: ignore[arg-type]
                               drivers.lidar, drivers.imu, drivers.motors, mode)
            self.stack = stack = stack_factory(ctx)
            es.callback(getattr(stack, "close", lambda: None))
            self.t_start = t0 = self.clock.now()
            live.max_catch_up_steps = 0  # the set-up (the stack's warm-up) is not the mission
            runner = FaultRunner(self.faults, devices, self.clock, origin_s=t0)
            observer = FaultObserver(self.faults, runner, period_s=1.0 / cfg.loop.rate_hz,
                                     timeouts_s={"lidar": cfg.safety.scan_timeout_s,
                                                 "motors": cfg.safety.wheel_timeout_s,
                                                 "imu": self.imu.stale_after_s},
                                     slack_s=NOTICE_SLACK_S)
            runner.start()
            es.callback(runner.stop)
            body = _HilBody(self, stack, t0 + s.time_limit_s, observer, progress, progress_every_s)
            self.loop = ControlLoop(self.clock, body, cfg.loop.rate_hz)
            report = self.loop.run()
            runner.stop()
            t_end = self.clock.now()
            counters = self._counters(devices)
        wall_s = time.perf_counter() - wall0
        out: dict[str, Any] = {"scenario": s.name, "seed": self.seed, "mode": mode}
        self.recorder.stack_outcome = getattr(stack, "outcome", None)
        out.update(self.recorder.result())
        out["time_s"] = round((self.recorder.t[-1] if self.recorder.t else t_end) - t0, 6)
        out["stack_finished"] = bool(getattr(stack, "finished", False))
        out["stack_outcome"] = str(getattr(stack, "outcome", ""))
        out["physics_steps"] = world.steps
        out["control_cycles"] = self.recorder.cycles
        out["cycle_ms_p50"] = round(report.cycle_ms_p50, 4)
        out["cycle_ms_p99"] = round(report.cycle_ms_p99, 4)
        out["cycle_ms_max"] = round(report.cycle_ms_max, 4)
        out["overruns"] = report.overruns
        out["stage_ms"] = {k: {q: round(v, 4) for q, v in d.items()} for k, d in report.stage_ms.items()}
        extra = getattr(stack, "figures", None)
        if extra is not None:
            out.update(extra())
        completed = out["reached"] and out["collisions"] == 0
        out["hil"] = {
            "backends": {fam: getattr(hcfg.drivers, fam).backend for fam in ("lidar", "imu", "motors")},
            "lidar_scan_mode": self.scan_mode,
            "lidar_beams_per_revolution": self.beams_per_revolution,
            "motors_link": ("can " + self.can_interface) if self.motors_backend == "mcu_can" else "serial",
            "open_s": round(self.open_s, 4),
            "mission_wall_s": round(t_end - t0, 4),
            "world_max_catch_up_steps": live.max_catch_up_steps,
            **counters,
            "faults": observer.report(bool(completed)),
            "fault_errors": list(runner.errors),
        }
        out["wall_s"] = round(wall_s, 4)
        return out

    # ------------------------------------------------------------------------------------------
    def _start_devices(self, es: contextlib.ExitStack, live: LiveWorld, rng: np.random.Generator) -> Devices:
        cfg = self.config
        lp = cfg.drivers.lidar.params
        from robotnav.core.types import Pose2D

        feed = LidarFeed(live, Pose2D(lp.mount_x_m, lp.mount_y_m, lp.mount_yaw_rad),
                         upside_down=lp.upside_down, max_range_m=lp.range_max_m, rng=rng)
        lidar_emu = RPLidarEmulator(model=LIDAR_MODEL, rotation_hz=ROTATION_HZ, standard_sps=STANDARD_SPS,
                                    express_sps=EXPRESS_SPS, baudrate=lp.baudrate, ranges_at=feed,
                                    seed=self.seed, tick_s=LIDAR_TICK_S, clock=self.clock)
        es.callback(lidar_emu.stop)
        lidar_emu.start()
        board = BoardConfig(counts_per_rev=cfg.geometry.encoder_counts_per_rev)
        mcu_emu: SerialEmulator | CanEmulator
        if self.motors_backend == "mcu_can":
            node = getattr(cfg.drivers.motors.params, "node_id", 0)
            board = dataclasses.replace(board, node_id=node)
            mcu_emu = CanEmulator(WorldFirmware(board, live=live), channel=self.can_channel,
                                  interface=self.can_interface, seed=self.seed)
        else:
            baud = getattr(cfg.drivers.motors.params, "baud", 115200)
            mcu_emu = SerialEmulator(WorldFirmware(board, live=live), baud=baud, seed=self.seed)
        es.callback(mcu_emu.stop)
        mcu_emu.start()
        from scipy.spatial.transform import Rotation

        ip = cfg.drivers.imu.params
        imu_feed = ImuFeed(live, Rotation.from_euler("xyz", ip.mount_rpy_rad).as_matrix())
        smbus = FakeMpu9250(imu_feed, address=ip.address, clock=self.clock, noise_std=imu_feed.noise_std,
                            seed=self.seed)
        self.devices = Devices(lidar_emu, mcu_emu, smbus, board)
        return self.devices

    def _make_drivers(self, hcfg, smbus: FakeMpu9250, rngs: dict) -> Drivers:
        made: dict[str, Any] = {}
        for fam in ("lidar", "imu", "motors"):
            dc = getattr(hcfg.drivers, fam)
            cls = registry(fam).load(dc.backend, source=hcfg.source, key=f"drivers.{fam}.backend")
            deps = driver_deps(hcfg, fam, self.clock, rng=rngs[fam])
            if fam == "imu":
                deps = dataclasses.replace(deps, smbus=smbus)
            made[fam] = cls(dc.params, deps)
        lidar: Lidar = made["lidar"]
        imu: Imu = made["imu"]
        motors: MotorController = made["motors"]
        return Drivers(lidar=lidar, imu=imu, motors=motors)

    def _counters(self, devices: Devices) -> dict:
        mcu = devices.mcu_emu
        fw = mcu.firmware
        link_events: list[tuple[float, str, str]] = getattr(self.motors, "link_events", list)()
        return {
            "driver_counters": {"lidar": self.lidar.counters(), "imu": self.imu.counters(),
                                "motors": self.motors.counters()},
            "emulator_counters": {
                "lidar": {**dict(devices.lidar_emu.stats),
                          **{f"cmd_{k}": v for k, v in devices.lidar_emu.commands.items()}},
                "mcu": {**dict(mcu.counters), "fw_rx_errors": fw.rx_errors,
                        "fw_watchdog_trips": fw.watchdog_trips, "fw_hellos": fw.hellos},
                "i2c": dict(devices.smbus.transfers),
            },
            "motors_link_events": [[round(t - self.t_start, 4), k, r] for t, k, r in link_events],
            "driver_status_at_end": {"lidar": self.lidar.health().status, "imu": self.imu.health().status,
                                     "motors": self.motors.link_health().status},
        }

    # progress line -----------------------------------------------------------------------------
    def distance_to_goal(self) -> float:
        assert self.live is not None
        with self.live.now() as w:
            p = w.pose
        return math.hypot(p.x - self.scenario.goal_xy[0], p.y - self.scenario.goal_xy[1])

    def speed_mps(self) -> float:
        assert self.live is not None
        with self.live.now() as w:
            vx, vy, _ = w.body_twist
        return math.hypot(vx, vy)


def _warm_up() -> None:
    """Load (or compile) every numba kernel before any device opens: it holds the interpreter for
    seconds, starving the drivers' threads (on the robot ``robotnav warmup`` runs before the
    service opens its drivers, for the same reason)."""
    from robotnav.core.compiled import warm_up_all

    warm_up_all()


def _with_can_interface(cfg, interface: str):
    from robotnav.hil.config import _with_drivers

    m = cfg.drivers.motors
    return _with_drivers(cfg, motors=dataclasses.replace(m, params=dataclasses.replace(m.params, interface=interface)))


class _HilBody:
    """One loop cycle: the stack's, then the recorder (truth, under the world's lock), the fault
    observer and the progress line."""

    def __init__(self, m: HilMission, stack, limit: float, observer: FaultObserver, progress, every_s: float) -> None:
        self.m, self.stack, self.limit, self.observer = m, stack, limit, observer
        self.progress, self.every_s = progress, every_s
        self._next_progress = -math.inf

    def cycle(self, now: float, stages) -> bool:
        stack = self.stack
        keep = stack.cycle(now, stages)
        with stages("recorder"):
            assert self.m.live is not None
            with self.m.live.now():
                self.m.recorder.on_cycle(now, stack)
            rec = getattr(stack, "last_record", None)
            cause = rec.safety_cause if rec is not None else ""
            safety = getattr(stack, "safety", None)
            stopped = safety is None or safety.last_command == ZERO_TWIST
            noticed = {"lidar": cause.startswith("lidar stale"),
                       "motors": cause.startswith("wheel state stale"),
                       "imu": not stack.imu.health().ok}
            stop_device = "lidar" if noticed["lidar"] else "motors" if noticed["motors"] else None
            self.observer.on_cycle(now - self.m.t_start, noticed, stopped, stop_device if stopped else None)
        if self.progress is not None and now >= self._next_progress:
            self.progress(self.m)
            self._next_progress = now + self.every_s
        return keep is not False and not getattr(stack, "finished", False) and now < self.limit - 1e-9
