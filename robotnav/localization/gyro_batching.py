"""Gyro samples fused in groups (the localiser's ``gyro_batch_s``).

The samples between two odometry measurements form a run. The run's first sample is fused on its
own (so odometry's coarse yaw rate never stands for longer than one gyro interval), the rest in
groups spanning at most ``batch_s``, each as its mean rate at its mean stamp with the variance
divided by the number of samples. Under the filter's constant-rate, white-acceleration model this
is nearly the information of the separate samples (the yaw between two group means is integrated
by the trapezoid rule, through the yaw/rate correlation), at about half the filter updates per
control cycle. Other measurements (scans, poses, the magnetometer) do not cut a run.

A late sample, or a late odometry measurement, regroups the run it falls in (the localiser
re-filters from there), so the grouping depends on the stamps only, not on the arrival order.
"""

from __future__ import annotations

import math
from typing import Sequence, Union

import numpy as np

from robotnav.localization.ekf import GYRO
from robotnav.localization.measurements import (
    GyroMeasurement,
    GyroSample,
    Measurement,
    YawRateMeasurement,
)

Item = Union[GyroSample, Measurement]
"""What is regrouped: raw gyro samples and the other measurements, in stamp order."""


def item_order(it: Item) -> tuple[float, int]:
    return (it[0], it[1]) if isinstance(it, tuple) else (it.t, it.seq)


class GyroBatcher:
    def __init__(self, batch_s: float, gyro_var: float) -> None:
        self.batch_s = batch_s
        self.gyro_var = gyro_var  # one sample's rate variance (rad/s)^2

    def group(self, samples: list[GyroSample], lead: bool) -> GyroMeasurement:
        """One gyro measurement from samples: mean rate at the mean stamp."""
        n = len(samples)
        t = math.fsum(smp[0] for smp in samples) / n
        z = np.array([math.fsum(smp[2] for smp in samples) / n])
        return GyroMeasurement(t, samples[0][1], z, np.array([[self.gyro_var / n]]), GYRO,
                               samples=samples, lead=lead)

    def affects(self, g: GyroMeasurement, new: Sequence[Measurement]) -> bool:
        """Whether the newest gyro measurement before the ``new`` ones (sorted) changes with them."""
        if new[0].t < g.samples[-1][0]:
            return True  # something lands inside its span: a sample joins, or odometry splits it
        first = next((r for r in new if isinstance(r, YawRateMeasurement)), None)
        return (isinstance(first, GyroMeasurement) and not g.lead
                and first.t - g.samples[0][0] <= self.batch_s)

    def regroup(self, items: list[Item], lead: bool) -> list[Measurement]:
        """Group the gyro samples among ``items`` (sorted by stamp, then arrival) into
        measurements, keeping the other measurements in place; ``lead``: whether the first sample
        follows a yaw-rate measurement of odometry (or the window's start)."""
        width = self.batch_s
        out: list[Measurement] = []
        run: list[GyroSample] = []
        for it in items:
            if isinstance(it, tuple):
                if lead or width <= 0.0:
                    out.append(self.group([it], lead))
                    lead = False
                    continue
                if run and it[0] - run[0][0] > width:
                    out.append(self.group(run, False))
                    run = []
                run.append(it)
            else:
                if isinstance(it, YawRateMeasurement):
                    if run:
                        out.append(self.group(run, False))
                        run = []
                    lead = True
                out.append(it)
        if run:
            out.append(self.group(run, False))
        out.sort(key=Measurement.order)
        return out
