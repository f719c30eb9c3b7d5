"""The configurations of a hardware-in-the-loop run, derived from the robot's own.

:func:`hil_config`: the robot's configuration (``config/robot.yaml``) with its real backends kept
and their device paths pointed at the emulators: the lidar's and the MCU's ports at the
pseudo-terminals, the MCU on CAN at python-can's in-process ``virtual`` bus. Every other key (the
backends' own parameters, the safety layer's timeouts, the loop rate) is the robot's.

:func:`sim_twin_config`: the same robot on the ``sim`` backends, shaped like the emulated devices
(beams per revolution, rotation rate, the MCU's watchdog): the run HIL results are compared with.
"""

from __future__ import annotations

import dataclasses

from drivers.imu.sim import SimImu
from drivers.lidar.sim import SimLidar
from drivers.motors.mcu_can import McuCan
from drivers.motors.mcu_driver import McuLinkParams
from drivers.motors.sim import SimMotors
from robotnav.config import DriverConfig, RobotConfig
from robotnav.core.errors import ConfigError

#: the real backends HIL can run, per family
REAL_BACKENDS = {"lidar": ("rplidar",), "imu": ("mpu9250",), "motors": ("mcu_serial", "mcu_can")}
MOTOR_LINKS = ("config", "serial", "can")


def check_real_backends(cfg: RobotConfig) -> None:
    """ConfigError (one line) unless every driver is a real backend HIL has an emulator for."""
    for fam, names in REAL_BACKENDS.items():
        got = getattr(cfg.drivers, fam).backend
        if got not in names:
            raise ConfigError(cfg.source or "<config>", f"drivers.{fam}.backend",
                              f"{' or '.join(names)} (--hil runs the robot's real backends against "
                              f"their emulators; use the robot's config, e.g. --config robot)", repr(got))


def _with_drivers(cfg: RobotConfig, **families: DriverConfig) -> RobotConfig:
    drivers = dataclasses.replace(cfg.drivers, **families)
    out = dataclasses.replace(cfg, drivers=drivers)
    object.__setattr__(out, "source", cfg.source)  # an init=False field: replace() drops it
    return out


def motors_backend(cfg: RobotConfig, link: str = "config") -> str:
    """The motor backend a run uses: the config's, or the one ``link`` (serial, can) names."""
    if link == "config":
        return cfg.drivers.motors.backend
    return {"serial": "mcu_serial", "can": "mcu_can"}[link]


def hil_config(cfg: RobotConfig, *, lidar_port: str, motors_port: str = "", can_channel: str = "",
               link: str = "config") -> RobotConfig:
    """The robot's config with its devices at the emulators (see the module's docstring)."""
    check_real_backends(cfg)
    d = cfg.drivers
    lidar = dataclasses.replace(d.lidar, params=dataclasses.replace(d.lidar.params, port=lidar_port))
    backend = motors_backend(cfg, link)
    mp = d.motors.params
    if backend == "mcu_serial":
        from drivers.motors.mcu_serial import McuSerial

        sp = mp if isinstance(mp, McuSerial.Params) else McuSerial.Params(**_link_fields(mp))
        motors = DriverConfig("motors", "mcu_serial", dataclasses.replace(sp, port=motors_port))
    else:
        cp = mp if isinstance(mp, McuCan.Params) else McuCan.Params(**_link_fields(mp, keep_timeout=False))
        motors = DriverConfig("motors", "mcu_can", dataclasses.replace(cp, interface="virtual",
                                                                       channel=can_channel))
    return _with_drivers(cfg, lidar=lidar, motors=motors)


def _link_fields(params, keep_timeout: bool = True) -> dict:
    """The transport-independent keys of a motor-MCU section (watchdog, heartbeat, timeouts...).
    Going serial → CAN keeps CAN's own link timeout default unless the section set one."""
    names = [f.name for f in dataclasses.fields(McuLinkParams)]
    out = {n: getattr(params, n) for n in names}
    if not keep_timeout and params.link_timeout_s == McuLinkParams.link_timeout_s:
        out.pop("link_timeout_s")
    return out


def samples_per_revolution(scan_mode: str, rotation_hz: float, standard_sps: float,
                           express_sps: float) -> int:
    return round((express_sps if scan_mode == "express" else standard_sps) / rotation_hz)


def sim_twin_config(cfg: RobotConfig, *, beams: int, rotation_hz: float) -> RobotConfig:
    """The robot on the ``sim`` backends: a lidar of ``beams`` per revolution at ``rotation_hz``
    with the real one's mount and range, the simulated IMU, the simulated MCU with the real
    one's watchdog. The safety layer, the loop and everything else are the robot's."""
    check_real_backends(cfg)
    lp = cfg.drivers.lidar.params
    lidar = SimLidar.Params(beams=beams, rate_hz=rotation_hz, range_min_m=lp.range_min_m,
                            range_max_m=lp.range_max_m, mount_x_m=lp.mount_x_m, mount_y_m=lp.mount_y_m,
                            mount_yaw_rad=lp.mount_yaw_rad)
    motors = SimMotors.Params(watchdog_s=cfg.drivers.motors.params.watchdog_s)
    return _with_drivers(cfg, lidar=DriverConfig("lidar", "sim", lidar),
                         imu=DriverConfig("imu", "sim", SimImu.Params()),
                         motors=DriverConfig("motors", "sim", motors))
