"""The robot configuration: YAML → typed frozen dataclasses, validated on load.

``load_config(path)`` returns a :class:`RobotConfig` or raises :class:`ConfigError` with one line:
``config/robot.yaml: limits.max_vx_mps: expected a number > 0, got -0.5``. Each subsystem owns the
dataclass of its own section (``robotnav/<subsystem>/params.py``); this module assembles them.
Driver sections name a backend, and the backend's own ``Params`` validate the remaining keys.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
from typing import Any, Literal

from drivers.imu.calibration import ImuCalibration
from drivers.registry import registry
from robotnav.calibration.schema import CalibrationSection
from robotnav.control.params import DWAParams
from robotnav.core.configschema import Context, Invalid, _show, load_file, load_section, param
from robotnav.core.errors import ConfigError
from robotnav.localization.params import LocalizationParams
from robotnav.maps.params import MapParams
from robotnav.navigation.params import NavigationParams
from robotnav.perception.params import PerceptionParams
from robotnav.planning.params import PlannerParams
from robotnav.sim.params import SimParams

# The DWA's clearance window (a distance transform every cycle): 500 x 500 cells is ~60x the
# default's 62 x 62 (0.64 m/s x 1.5 s plus margins, at 5 cm).
MAX_DWA_WINDOW_CELLS = 250_000


@dataclasses.dataclass(frozen=True)
class GeometryConfig:
    wheel_radius_m: float = param(ge=0.005, le=0.5)
    lx_m: float = param(ge=0.01, le=2.0, doc="half wheelbase: centre to front axle")
    ly_m: float = param(ge=0.01, le=2.0, doc="half track: centre to wheel contact, sideways")
    footprint_radius_m: float = param(ge=0.02, le=3.0)
    # 1 048 576 = a 4096-line quadrature encoder (16 384 counts) behind a 64:1 gearbox
    encoder_counts_per_rev: int = param(ge=1, le=1 << 20)


@dataclasses.dataclass(frozen=True)
class LimitsConfig:
    # an indoor robot: 5 m/s is a sprint, 20 rad/s three turns a second, 20 m/s^2 two g
    max_vx_mps: float = param(gt=0, le=5.0)
    max_vy_mps: float = param(ge=0, le=5.0)
    max_wz_radps: float = param(gt=0, le=20.0)
    max_ax_mps2: float = param(gt=0, le=20.0)
    max_ay_mps2: float = param(gt=0, le=20.0)
    max_alpha_radps2: float = param(gt=0, le=100.0, doc="angular acceleration limit")
    max_wheel_speed_radps: float = param(gt=0, le=500.0)
    min_vx_mps: float = param(0.0, ge=-5.0, le=0, doc="most negative forward speed (reversing)")


@dataclasses.dataclass(frozen=True)
class DriverConfig:
    """``{backend: NAME, ...}``: the backend's name and its validated Params."""

    family: str
    backend: str
    params: Any

    @classmethod
    def for_family(cls, family: str, data: Any, ctx: Context, prefix: str) -> DriverConfig:
        if not isinstance(data, dict):
            raise ConfigError(ctx.source, prefix, "a mapping with a backend key", _show(data))
        if "backend" not in data:
            names = ", ".join(registry(family).names())
            raise ConfigError(ctx.source, f"{prefix}.backend", f"a backend name ({names})", "nothing (missing key)")
        name = data["backend"]
        if not isinstance(name, str):
            names = ", ".join(registry(family).names())
            raise ConfigError(ctx.source, f"{prefix}.backend", f"a backend name ({names})", _show(name))
        backend_cls = registry(family).load(str(name), source=ctx.source, key=f"{prefix}.backend")
        rest = {k: v for k, v in data.items() if k != "backend"}
        params = load_section(backend_cls.Params, rest, ctx, prefix)
        return cls(family=family, backend=str(name), params=params)


@dataclasses.dataclass(frozen=True)
class DriversConfig:
    lidar: DriverConfig
    imu: DriverConfig
    motors: DriverConfig

    @classmethod
    def from_config(cls, data: Any, ctx: Context, prefix: str) -> DriversConfig:
        if not isinstance(data, dict):
            raise ConfigError(ctx.source, prefix, "a mapping with lidar, imu and motors", _show(data))
        families = ("lidar", "imu", "motors")
        for k in data:
            if k not in families:
                raise ConfigError(ctx.source, f"{prefix}.{k}", "a known key (imu, lidar, motors)", "an unknown key")
        out = {}
        for fam in families:
            if fam not in data:
                raise ConfigError(ctx.source, f"{prefix}.{fam}", "a driver section with a backend", "nothing (missing key)")
            out[fam] = DriverConfig.for_family(fam, data[fam], ctx, f"{prefix}.{fam}")
        return cls(**out)


@dataclasses.dataclass(frozen=True)
class SafetyParams:
    stop_margin_m: float = param(0.02, ge=0, le=2.0, doc="stop zone = footprint radius + this (+ braking distance), along the motion; keep it below map.inflation_margin_m so a robot on its path is not stopped")
    scan_timeout_s: float = param(0.5, ge=0.01, le=10.0)
    wheel_timeout_s: float = param(0.2, ge=0.01, le=10.0)


@dataclasses.dataclass(frozen=True)
class LoopParams:
    # Below 1 Hz the robot (up to max_vx_mps, 0.5 m/s here) moves farther than its footprint
    # between two decisions and every timeout of the safety layer (0.2-0.5 s) and of the MCU's
    # watchdog expires within one cycle: it could not stop in time. Above 200 Hz a cycle of the
    # stack (~4 ms here, ~40 ms on the Pi) no longer fits.
    rate_hz: float = param(20.0, ge=1.0, le=200, doc="control loop rate; 1-200 Hz")
    split_scan_cycles: bool = param(
        False, doc="a new scan is processed (scan match, perception) in a cycle of its own and the "
                   "DWA runs in the next, so a cycle costs the larger of the two instead of their sum; "
                   "with the lidar at half the loop rate the DWA then runs at half the loop rate")
    balance_scan_cycles: bool = param(
        True, doc="work that can wait a cycle leaves a cycle that processes a new scan: the scan's update "
                  "of the local obstacle layer runs in the next cycle, and a periodic replan's request "
                  "or result waits up to one cycle (the scan's points, the tracks and the DWA stay in "
                  "the scan's cycle; a replan for a reason never waits). With the lidar slower than the "
                  "loop, a scan's cost is then shared by two cycles; the layer comes out the same, and "
                  "only a replan or blocked-path check in the scan's cycle sees it one scan old")


@dataclasses.dataclass(frozen=True)
class RobotConfig:
    drive: Literal["mecanum", "differential"]
    geometry: GeometryConfig
    limits: LimitsConfig
    drivers: DriversConfig
    map: MapParams = dataclasses.field(default_factory=MapParams)
    planner: PlannerParams = dataclasses.field(default_factory=PlannerParams)
    dwa: DWAParams = dataclasses.field(default_factory=DWAParams)
    perception: PerceptionParams = dataclasses.field(default_factory=PerceptionParams)
    localization: LocalizationParams = dataclasses.field(default_factory=LocalizationParams)
    navigation: NavigationParams = dataclasses.field(default_factory=NavigationParams)
    safety: SafetyParams = dataclasses.field(default_factory=SafetyParams)
    loop: LoopParams = dataclasses.field(default_factory=LoopParams)
    sim: SimParams = dataclasses.field(default_factory=SimParams)  # the simulator's physics only
    calibration: CalibrationSection = dataclasses.field(default_factory=CalibrationSection)  # robotnav calibrate
    source: str = dataclasses.field(default="", init=False, compare=False)

    def check(self) -> None:
        if self.drive == "differential" and self.limits.max_vy_mps != 0:
            raise Invalid("limits.max_vy_mps", "0 for a differential drive", self.limits.max_vy_mps)
        lim, g = self.limits, self.geometry
        # the wheels must be able to reach the body speed limits
        need = lim.max_vx_mps / g.wheel_radius_m
        if need > lim.max_wheel_speed_radps + 1e-9:
            raise Invalid("limits.max_wheel_speed_radps",
                          f"a number >= max_vx_mps / wheel_radius_m ({need:.3g})", lim.max_wheel_speed_radps)
        # the DWA's clearance window, built every cycle, spans the farthest rollout plus margins
        d = self.dwa
        speed = math.hypot(max(lim.max_vx_mps, -lim.min_vx_mps), lim.max_vy_mps)
        side_m = 2 * (speed * d.sim_time_s + d.stob_cap_m + g.footprint_radius_m + 2 * d.local_resolution_m)
        cells = round(side_m / d.local_resolution_m) ** 2
        if cells > MAX_DWA_WINDOW_CELLS:
            raise Invalid("dwa.local_resolution_m",
                          f"a clearance window of at most {MAX_DWA_WINDOW_CELLS} cells a cycle "
                          "(side 2 (max speed x dwa.sim_time_s + margins) / dwa.local_resolution_m)",
                          f"{d.local_resolution_m:g}: {side_m:.1f} m sides, {cells} cells")


def load_config(path: str | pathlib.Path) -> RobotConfig:
    """Load and validate a robot configuration file; its ``calibration`` is applied (see
    :func:`apply_calibration`)."""
    cfg = apply_calibration(load_file(RobotConfig, path), str(path))
    object.__setattr__(cfg, "source", str(path))
    return cfg


def apply_calibration(cfg: RobotConfig, source: str = "") -> RobotConfig:
    """The config with its ``calibration`` section's estimates in the places the stack reads:
    the wheel radius and ``lx_m + ly_m`` (scaled together, their ratio kept) in ``geometry``, the
    lidar's mount in its driver's Params, and a magnetometer calibration marks the localiser's
    magnetometer calibrated (the IMU driver applies the IMU terms: :func:`imu_calibration`)."""
    data = cfg.calibration.data
    out = cfg
    if data.odometry is not None:
        g = out.geometry
        od = data.odometry
        k = 1.0 if od.lever_m is None else od.lever_m / (g.lx_m + g.ly_m)
        geom = dataclasses.replace(g, wheel_radius_m=od.wheel_radius_m, lx_m=g.lx_m * k, ly_m=g.ly_m * k)
        out = dataclasses.replace(out, geometry=geom)
    if data.lidar is not None:
        lp = out.drivers.lidar.params
        if not all(hasattr(lp, f) for f in ("mount_x_m", "mount_y_m", "mount_yaw_rad")):
            raise ConfigError(source, "calibration.lidar", f"a lidar backend with a mount (drivers.lidar.backend "
                              f"{out.drivers.lidar.backend} has none)")
        lp = dataclasses.replace(lp, mount_x_m=data.lidar.mount_x_m, mount_y_m=data.lidar.mount_y_m,
                                 mount_yaw_rad=data.lidar.mount_yaw_rad)
        drivers = dataclasses.replace(out.drivers, lidar=dataclasses.replace(out.drivers.lidar, params=lp))
        out = dataclasses.replace(out, drivers=drivers)
    imu = data.imu
    if imu is not None and any(v is not None for v in imu.mag_hard_iron_uT):
        mag = out.localization.magnetometer
        if mag.hard_iron_T is None:  # the driver corrects the samples: the localiser takes them as they come
            loc = dataclasses.replace(out.localization,
                                      magnetometer=dataclasses.replace(mag, hard_iron_T=(0.0, 0.0, 0.0)))
            out = dataclasses.replace(out, localization=loc)
    if out is not cfg:
        try:
            out.check()
        except Invalid as e:
            raise ConfigError(source, e.key, e.expected + " (with the calibration applied)",
                              None if e.got is None else _show(e.got)) from None
    return out


def imu_calibration(cfg: RobotConfig) -> ImuCalibration | None:
    """The IMU terms of the config's ``calibration`` section for the IMU driver (None: none given;
    a term that could not be observed is left uncorrected)."""
    imu = cfg.calibration.data.imu
    if imu is None:
        return None

    def vec(v, scale: float = 1.0) -> tuple[float, float, float]:
        return (0.0 if v[0] is None else v[0] * scale, 0.0 if v[1] is None else v[1] * scale,
                0.0 if v[2] is None else v[2] * scale)

    return ImuCalibration(gyro_bias_radps=vec(imu.gyro_bias_radps), accel_offset_mps2=vec(imu.accel_bias_mps2),
                          mag_hard_iron_T=vec(imu.mag_hard_iron_uT, 1e-6), mag_soft_iron=imu.mag_soft_iron)
