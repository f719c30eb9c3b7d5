"""The localiser's pieces on their own: gyro batching, the re-filter window, the health checks."""

import math

import numpy as np
import pytest

from robotnav.localization.ekf import GYRO, N_STATE, ODOM, POSE, YAW
from robotnav.localization.gyro_batching import GyroBatcher
from robotnav.localization.health import HealthMonitor
from robotnav.localization.history import MeasurementHistory
from robotnav.localization.measurements import (
    GyroMeasurement,
    GyroSample,
    ScanMatchMeasurement,
    WheelMeasurement,
)
from robotnav.localization.params import LocalizationParams

VAR = 1e-4


def _odom(t, seq):
    return WheelMeasurement(t, seq, np.zeros(3), np.ones(3), ODOM)


def _samples(t0, n, seq0, dt=0.01):
    return [GyroSample(round(t0 + dt * i, 9), seq0 + i, 0.1 * (seq0 + i)) for i in range(n)]


def test_a_run_of_gyro_samples_is_cut_after_odometry_and_at_the_batch_width():
    b = GyroBatcher(batch_s=0.045, gyro_var=VAR)
    smp = _samples(0.01, 9, 1)  # 0.01 .. 0.09 s
    out = b.regroup([_odom(0.0, 0), *smp, _odom(0.1, 10), *_samples(0.11, 2, 11)], lead=False)
    gyro = [m for m in out if isinstance(m, GyroMeasurement)]
    assert [len(g.samples) for g in gyro] == [1, 5, 3, 1, 1]  # alone after odometry, then <= 0.045 s
    assert [g.lead for g in gyro] == [True, False, False, True, False]
    g = gyro[1]  # 0.02 .. 0.06 s
    assert g.t == pytest.approx(0.04) and g.z[0] == pytest.approx(np.mean([s.rate_radps for s in smp[1:6]]))
    assert g.R[0, 0] == pytest.approx(VAR / 5)  # the variance of a mean of five
    assert [m.t for m in out] == sorted(m.t for m in out)
    assert isinstance(out[0], WheelMeasurement) and isinstance(out[4], WheelMeasurement) and len(out) == 7


def test_gyro_batching_off_fuses_each_sample_and_other_measurements_do_not_cut_a_run():
    each = GyroBatcher(batch_s=0.0, gyro_var=VAR).regroup(_samples(0.0, 4, 0), lead=False)
    assert [len(g.samples) for g in each] == [1, 1, 1, 1]
    scan = ScanMatchMeasurement(0.025, 99, np.zeros(3), np.eye(3), POSE)
    items = sorted([*_samples(0.0, 4, 0), scan], key=lambda it: (it[0], it[1]) if isinstance(it, tuple) else (it.t, it.seq))
    out = GyroBatcher(batch_s=0.05, gyro_var=VAR).regroup(items, lead=False)
    assert [len(m.samples) if isinstance(m, GyroMeasurement) else "scan" for m in out] == [4, "scan"]  # one group, at its mean stamp


def test_a_new_measurement_affects_the_group_it_lands_in_or_extends():
    b = GyroBatcher(batch_s=0.05, gyro_var=VAR)
    g = b.group(_samples(0.0, 3, 0), lead=False)  # 0.00 .. 0.02 s
    assert b.affects(g, [_odom(0.015, 9)])  # inside its span: splits it
    assert b.affects(g, [GyroMeasurement(0.04, 9, None, None, GYRO)])  # joins it (within 0.05 s)
    assert not b.affects(g, [GyroMeasurement(0.06, 9, None, None, GYRO)])  # starts a new group
    assert not b.affects(g, [_odom(0.03, 9)])  # after it: odometry ends the run
    lead = b.group(_samples(0.0, 1, 0), lead=True)
    assert not b.affects(lead, [GyroMeasurement(0.01, 9, None, None, GYRO)])  # a lead sample stands alone


def _state(t):
    x = np.full(N_STATE, t)
    return x, np.eye(N_STATE) * (1 + t)


def _fused(rec):
    rec.x, rec.P = _state(rec.t)
    return rec


def test_the_window_restarts_before_a_late_stamp_and_prunes_its_oldest_records():
    h = MeasurementHistory(0.0, *_state(0.0))
    for i in range(1, 11):  # odometry at 0.1 .. 1.0 s, a gyro group at 0.55 s
        h.append(_fused(_odom(0.1 * i, i)))
        if i == 5:
            h.append(_fused(GyroMeasurement(0.55, 50, np.zeros(1), np.eye(1), GYRO, samples=[], lead=True)))
    i = h.insertion_point(0.35)
    assert h.records[i].t == pytest.approx(0.4) and h.snapshot_before(i)[0] == pytest.approx(0.3)
    assert h.snapshot_before(0)[0] == 0.0  # before every record: the base
    at = h.insertion_point(h.records[3].t)  # an equal stamp goes after the record already there
    assert at == 4
    assert h.last_yaw_rate_before(i) == i - 1
    assert h.state_before(0.57)[0] == pytest.approx(0.55)
    h.prune(0.58)
    assert [round(r.t, 2) for r in h.records] == [0.6, 0.7, 0.8, 0.9, 1.0]
    assert h.base[0] == pytest.approx(0.55) and np.array_equal(h.base[1], _state(0.55)[0])
    assert h.base_lead is False  # the newest yaw-rate record pruned was a gyro group
    h.prune(0.65)
    assert h.base_lead is True  # ... now odometry
    taken = h.take_from(2)
    assert [round(r.t, 2) for r in taken] == [0.9, 1.0] and len(h) == 2
    h.rebase(2.0, *_state(2.0))
    assert len(h) == 0 and h.base[0] == 2.0 and h.base_lead


def test_health_says_why_the_estimate_is_not_trusted():
    p = LocalizationParams()
    m = HealthMonitor(p, scan_matching=True, t=0.0)
    x, P = np.zeros(N_STATE), np.eye(N_STATE) * 0.01 ** 2
    assert m.check(x, P, 0.3) == (True, "")
    m.wheels_heard(0.3)
    m.wheels_heard(0.2)  # an older report (regrouped, replayed) does not turn the clock back
    ok, why = m.check(x, P, 0.3 + p.odom_timeout_s + 0.01)
    assert not ok and why.startswith("no wheel odometry for 0.51 s")
    wide = P.copy()
    wide[0, 0] = 0.4 ** 2
    assert m.check(x, wide, 0.3)[1].startswith("position uncertainty 0.400 m")
    turned = P.copy()
    turned[YAW, YAW] = 0.5 ** 2
    assert m.check(x, turned, 0.3)[1].startswith("yaw uncertainty 0.500 rad")
    bad = x.copy()
    bad[0] = math.nan
    assert m.check(bad, P, 0.3) == (False, "state is not finite")
    m.scan_not_used("too few inliers")
    m.wheels_heard(11.0)
    assert m.check(x, P, 11.0) == (False, "no scan match accepted for 11.0 s (last: too few inliers)")
    m.scan_accepted(10.5)
    assert m.check(x, P, 11.0) == (True, "")
    assert HealthMonitor(p, scan_matching=False, t=0.0).check(x, P, 0.4)[0]
