"""The re-filter window: the fused measurements of the last ``history_s``, in stamp order, each with
the filter state right after it, and the state just before the oldest of them (the base).

A measurement older than one already fused but inside the window is handled by restoring the
snapshot just before its stamp, fusing it there, and fusing the later ones again (the localiser
does the fusing; this class keeps the records and answers where to restart). The filter never
changes its ``x`` or ``P`` in place, so the snapshots share those arrays instead of copying them.
"""

from __future__ import annotations

import bisect

import numpy as np

from robotnav.localization.measurements import (
    GyroMeasurement,
    Measurement,
    WheelMeasurement,
    YawRateMeasurement,
)

Snapshot = tuple[float, np.ndarray, np.ndarray]
"""(t, x, P): a filter state at a time."""


def _stamp(r: Measurement) -> float:
    return r.t


class MeasurementHistory:
    def __init__(self, t: float, x: np.ndarray, P: np.ndarray) -> None:
        self.records: list[Measurement] = []
        self.base: Snapshot = (t, x, P)
        self.base_lead = True  # whether the first gyro sample after the base stands alone

    def __len__(self) -> int:
        return len(self.records)

    def rebase(self, t: float, x: np.ndarray, P: np.ndarray) -> None:
        """Forget every record: the window starts afresh from this state (a reset, a time jump)."""
        self.records.clear()
        self.base = (t, x, P)
        self.base_lead = True

    def insertion_point(self, t: float) -> int:
        """The index a measurement stamped ``t`` goes to (after the records with equal stamps)."""
        return bisect.bisect_right(self.records, t, key=_stamp)

    def last_yaw_rate_before(self, i: int) -> int:
        """The index of the newest odometry or gyro record before index ``i``; -1 if none."""
        k = i - 1
        hist = self.records
        while k >= 0 and not isinstance(hist[k], YawRateMeasurement):
            k -= 1
        return k

    def lead_after(self, k: int, restart: int) -> bool:
        """Whether the first gyro sample fused again from index ``restart`` stands alone, given
        ``k``, the newest yaw-rate record before the new measurements (-1: none)."""
        if k < 0:
            return self.base_lead
        r = self.records[k]
        return isinstance(r, WheelMeasurement) or (isinstance(r, GyroMeasurement) and restart == k and r.lead)

    def snapshot_before(self, i: int) -> Snapshot:
        """The state just before the record at index ``i``."""
        if i > 0:
            r = self.records[i - 1]
            assert r.x is not None and r.P is not None
            return r.t, r.x, r.P
        return self.base

    def take_from(self, i: int) -> list[Measurement]:
        """Remove and return the records from index ``i`` on (to be fused again)."""
        out = self.records[i:]
        del self.records[i:]
        return out

    def append(self, rec: Measurement) -> None:
        self.records.append(rec)

    def prune(self, horizon: float) -> None:
        """Drop the records older than ``horizon`` (keeping the newest), moving the base up."""
        hist = self.records
        n = 0
        while n < len(hist) - 1 and hist[n].t < horizon:
            n += 1
        if n:
            last = hist[n - 1]
            assert last.x is not None and last.P is not None
            self.base = (last.t, last.x, last.P)
            rates = [r for r in hist[:n] if isinstance(r, YawRateMeasurement)]
            if rates:
                self.base_lead = isinstance(rates[-1], WheelMeasurement)
            del hist[:n]

    def state_before(self, t: float) -> Snapshot:
        """The newest recorded state at or before ``t`` (the base if none; it may be after ``t``)."""
        i = bisect.bisect_right(self.records, t, key=_stamp)
        if i > 0:
            r = self.records[i - 1]
            assert r.x is not None and r.P is not None
            return r.t, r.x, r.P
        return self.base
