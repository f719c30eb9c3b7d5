"""Backend name → driver class, per device family (python-can's ``interface=`` registry).

A backend's module is imported only when that backend is chosen, so the robot never imports the
simulator and a laptop never needs smbus2 opened. An unknown name is a config error listing the
known names. There is no fallback: if the chosen backend cannot be imported or opened, that is an
error, never a silent switch to another backend.
"""

from __future__ import annotations

import importlib
from typing import Any, Mapping, Protocol

from drivers.base import DriverDeps
from robotnav.core.errors import ConfigError


class BackendClass(Protocol):
    """A backend class as the registry hands it out: its config keys and ``cls(params, deps)``
    (which returns the family's interface: a Lidar, an Imu or a MotorController)."""

    Params: type

    def __call__(self, params: Any, deps: DriverDeps) -> Any: ...


class Registry:
    """The backends of one device family, as ``name -> "module:Class"``."""

    def __init__(self, family: str, entries: Mapping[str, str]) -> None:
        self.family = family
        self._entries = dict(entries)

    def names(self) -> list[str]:
        return sorted(self._entries)

    def load(self, name: str, *, source: str = "<config>", key: str = "") -> BackendClass:
        """The backend class for ``name``; ConfigError if unknown or not importable."""
        key = key or f"drivers.{self.family}.backend"
        target = self._entries.get(name)
        if target is None:
            raise ConfigError(source, key, "one of " + ", ".join(self.names()), repr(name))
        module_name, _, cls_name = target.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as e:
            raise ConfigError(source, key, f"backend {name!r} to be importable",
                              f"{type(e).__name__}: {e}") from None
        return getattr(module, cls_name)


REGISTRIES: Mapping[str, Registry] = {
    "lidar": Registry("lidar", {
        "mock": "drivers.mock:MockLidar",
        "sim": "drivers.lidar.sim:SimLidar",
        "rplidar": "drivers.lidar.rplidar_backend:RPLidarBackend",
    }),
    "imu": Registry("imu", {
        "mock": "drivers.mock:MockImu",
        "sim": "drivers.imu.sim:SimImu",
        "mpu9250": "drivers.imu.mpu9250:Mpu9250",
    }),
    "motors": Registry("motors", {
        "mock": "drivers.mock:MockMotors",
        "sim": "drivers.motors.sim:SimMotors",
        "mcu_serial": "drivers.motors.mcu_serial:McuSerial",
        "mcu_can": "drivers.motors.mcu_can:McuCan",
    }),
}


def registry(family: str) -> Registry:
    return REGISTRIES[family]
