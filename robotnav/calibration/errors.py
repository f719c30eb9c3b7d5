"""The calibration's typed failure (exit 1): a fit that does not converge, a run that failed."""

from __future__ import annotations

from robotnav.core.errors import RobotnavError


class CalibrationFailed(RobotnavError):
    """The measurement could not give an estimate: one line naming the cause."""

    exit_status = 1
