"""Typed failures. The CLI turns each into one line and an exit status; nothing returns None."""

from __future__ import annotations


class RobotnavError(Exception):
    """Base class. ``exit_status`` is what the CLI exits with."""

    exit_status = 1


class ConfigError(RobotnavError):
    """A configuration, scenario or map file is wrong: one line naming file, key and expectation."""

    exit_status = 2

    def __init__(self, file: str, key: str, expected: str, got: str | None = None) -> None:
        self.file, self.key, self.expected, self.got = str(file), key, expected, got
        where = f"{self.file}: {key}: " if key else f"{self.file}: "
        msg = f"{where}expected {expected}" + (f", got {got}" if got is not None else "")
        super().__init__(msg.replace("\n", " "))


class MapError(RobotnavError):
    """A map file is missing or malformed."""

    exit_status = 2

    def __init__(self, file: str, problem: str) -> None:
        self.file, self.problem = str(file), problem
        super().__init__(f"{self.file}: {problem}".replace("\n", " "))


class UsageError(RobotnavError):
    """A command-line argument is wrong (beyond what argparse checks)."""

    exit_status = 2


class PlanningError(RobotnavError):
    """Base of the planner's typed failures."""


class OutsideMap(PlanningError):
    exit_status = 2


class StartOccupied(PlanningError):
    exit_status = 2


class GoalOccupied(PlanningError):
    exit_status = 2


class NoPath(PlanningError):
    exit_status = 1


class DeviceError(RobotnavError):
    """A device failed to open, answered wrongly, or went away."""

    exit_status = 1


class ProtocolVersionMismatch(DeviceError):
    def __init__(self, host_version: int, device_version: int) -> None:
        self.host_version, self.device_version = host_version, device_version
        super().__init__(
            f"motor controller speaks protocol version {device_version}, "
            f"this host speaks {host_version}: update the firmware or the host")
