"""The tracker's compiled Kalman maths against the filterpy / numpy formulation it replaced
(tests/perception_reference.py), on random tracks: the same hypothesis wins every update, and the
states agree to rounding."""

import collections
import math

import numpy as np
import pytest
from filterpy.kalman import predict as kf_predict

from robotnav.perception import _track_kernels as k
from robotnav.perception.params import PerceptionParams
from robotnav.perception.tracking import _WINDOW, Tracker, _Window
from tests import perception_reference as ref

_KINDS = {k.NONE: "none", k.SINCE_LAST: "since last", k.BEFORE: "before", k.REVERSAL: "reversal"}


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)


def _spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n) * rng.uniform(0.01, 1.0)


@pytest.mark.parametrize("seed", range(5))
def test_predict_is_f_p_ft_plus_q(seed):
    rng = np.random.default_rng(seed)
    x, P, Q, dt = rng.normal(size=4), _spd(rng, 4), _spd(rng, 4), rng.uniform(0.01, 0.5)
    want_x, want_P = kf_predict(x, P, ref.transition(dt), Q)
    k.predict(x, P, dt, Q)
    _close(x, want_x)
    _close(P, want_P)


@pytest.mark.parametrize("seed", range(5))
def test_gate_is_the_numpy_formulation(seed):
    rng = np.random.default_rng(seed)
    nt, nc = rng.integers(1, 6, size=2)
    X = rng.normal(size=(nt, 4))
    P = np.array([_spd(rng, 4) * 0.01 for _ in range(nt)])
    Z = X[rng.integers(nt, size=nc), :2] + rng.normal(0, 0.3, (nc, 2))
    dt = -rng.random(nc) * 0.1
    R = np.array([_spd(rng, 2) * 0.001 for _ in range(nc)])
    d2, ok = k.gate(X, P, Z, dt, R, 9.21, 0.8)
    want_d2, want_ok = ref.gate(X, P, Z, dt, R, 9.21, 0.8)
    _close(d2, want_d2)
    assert np.array_equal(ok, want_ok)


def _walker(rng, n):
    """Positions of someone walking, who now and then turns round or changes speed."""
    v = rng.uniform(-1.2, 1.2, 2)
    pos, out = rng.uniform(-2, 2, 2), []
    for _ in range(n):
        u = rng.random()
        if u < 0.12:
            v = -v * rng.uniform(0.9, 1.1)          # turns round
        elif u < 0.2:
            v = rng.uniform(-1.5, 1.5, 2)           # anything else
        pos = pos + 0.1 * v
        out.append(pos.copy())
    return out


def test_measure_is_the_reference_maneuver_decision():
    p = PerceptionParams()
    tracker = Tracker(p)  # its process-noise cache is the one the kernels are given
    maths = ref.Maths(p, tracker._q)
    kinds = collections.Counter()
    for seed in range(40):
        rng = np.random.default_rng(seed)
        x = np.array([0.0, 0.0, 0.0, 0.0])
        P = np.diag([1e-3, 1e-3, 1.0, 1.0])
        rx, rP, rx_upd, rP_upd = x.copy(), P.copy(), x.copy(), P.copy()   # the reference's track
        kx, kP, kx_upd, kP_upd = x.copy(), P.copy(), x.copy(), P.copy()   # the kernels'
        recent: collections.deque = collections.deque(maxlen=_WINDOW)
        w = _Window()
        t = t_upd = 0.0
        path = _walker(rng, 30)
        x[:2] = rx[:2] = kx[:2] = rx_upd[:2] = kx_upd[:2] = path[0]
        for z_true in path[1:]:
            dt = 0.1 + rng.normal(0, 0.002)
            if rng.random() < 0.1:
                dt += 0.1  # a missed scan
            t += dt
            Q = tracker._q(dt)
            rx, rP = kf_predict(rx, rP, ref.transition(dt), Q)
            k.predict(kx, kP, dt, Q)
            z = z_true + rng.normal(0, 0.03, 2)
            R = np.eye(2) * 0.03 ** 2 + (np.outer(*[rng.normal(size=2)] * 2) * 0.01 if rng.random() < 0.2 else 0)
            hdt = -rng.random() * 0.1
            outside, moving, partial = rng.random() < 0.1, rng.random() < 0.8, rng.random() < 0.1
            kind, rx, rP = maths.measure(rx, rP, rx_upd, rP_upd, t_upd, recent, t, z, R, ref.meas_h(hdt),
                                         outside, moving, partial)
            got, w.n = k.measure(kx, kP, kx_upd, kP_upd, t_upd, t, z, R, hdt, tracker._q(t - t_upd), outside,
                                 moving and not partial, maths._log_no_maneuver, maths._log_maneuver,
                                 maths._log_reversal, p.maneuver_speed_change_std_mps,
                                 p.reversal_speed_std_mps, w.n, w.s, w.z, w.white, w.R, w.x0, w.P0, w.Q)
            rx_upd, rP_upd, t_upd = rx.copy(), rP.copy(), t
            assert _KINDS[got] == kind
            kinds[kind] += 1
            _close(kx, rx)
            _close(kP, rP)
            _close(kx_upd, rx)
            assert w.n == len(recent)
            for i, rec in enumerate(recent):
                assert (w.s[i, k.T], w.s[i, k.T0], w.s[i, k.WHITE_OK]) == (rec.t, rec.t0, rec.white is not None)
                _close(w.s[i, k.LL], rec.ll)
                _close(w.x0[i], rec.x0)
    assert all(kinds[name] > 0 for name in _KINDS.values()), kinds


def test_a_reversal_is_found_from_the_first_scan_that_shows_it():
    """Behaviour through Tracker: a walker at 1 m/s turning round is re-estimated at once."""
    from robotnav.perception.clusters import Cluster

    tracker = Tracker(PerceptionParams())
    t, pos, v = 0.0, np.array([0.0, 0.0]), np.array([1.0, 0.0])
    for i in range(20):
        if i == 12:
            v = -v
        t += 0.1
        pos = pos + 0.1 * v
        tracker.update(t, [Cluster(centre=pos.copy(), radius=0.2, count=10, centroid=pos.copy(), range_m=2.0,
                                   los=np.array([0.0, 1.0]))])
        if i == 13:
            (track,) = tracker.tracks()
            assert track.velocity[0] < -0.5 and math.isclose(track.position[0], pos[0], abs_tol=0.1)
    assert tracker.counters["reversals"] >= 1


def _updates(seed):
    """A random track's updates (time, state, clipped, radius): a walker who stops, starts and
    turns, with jitter, clipped views and radii that change."""
    rng = np.random.default_rng(seed)
    pos, vel = rng.uniform(-3, 3, 2), rng.normal(0, 0.6, 2)
    for i in range(120):
        if rng.random() < 0.05:
            vel = rng.normal(0, 0.6, 2) * rng.integers(0, 2)
        pos = pos + 0.1 * vel + rng.normal(0, 0.03, 2)
        x = np.array([pos[0], pos[1], vel[0] + rng.normal(0, 0.05), vel[1] + rng.normal(0, 0.05)])
        yield 0.1 * i + rng.uniform(-0.01, 0.01), x, bool(rng.random() < 0.2), float(rng.uniform(0.1, 0.4))


def _classified(seed):
    """(reference, kernel) decisions after each update of ``_updates(seed)``: the numpy rule on
    the list of updates, the compiled one through the tracker's ring of arrays (small, so it
    fills, compacts and grows), both windows pruned as the tracker prunes them."""
    from robotnav.perception.tracking import _CLIPPED_MOVE_FACTOR, _History

    p = PerceptionParams()
    hist, ring = collections.deque(), _History(capacity=4)
    moving_ref = moving = False
    out = []
    for i, (t, x, clipped, radius) in enumerate(_updates(seed)):
        hist.append((t, x[:2].copy(), clipped, radius))
        while len(hist) > 2 and t - hist[1][0] >= p.moving_window_s:
            hist.popleft()
        ring.append(t, float(x[0]), float(x[1]), clipped, radius)
        ring.prune(t, p.moving_window_s)
        assert len(ring) == len(hist) and len(ring.t) <= 32  # pruned rows reclaimed, not grown per update
        moving_ref = ref.classify(list(hist), x, t, moving_ref, i >= 2, p, _CLIPPED_MOVE_FACTOR)
        moving = bool(k.classify(ring.t, ring.x, ring.y, ring.clip, ring.r, ring.lo, ring.hi, x, t,
                                 moving, i >= 2, p.moving_min_displacement_m,
                                 p.moving_min_displacement_per_radius, p.moving_speed_mps,
                                 _CLIPPED_MOVE_FACTOR))
        out.append((moving_ref, moving))
    return out


def test_classify_is_the_numpy_rule_bit_for_bit():
    """Moving or static after every update of eight random tracks: the compiled rule decides as
    the numpy one, and the histories reach both classes (so the comparison means something)."""
    decisions = [d for seed in range(8) for d in _classified(seed)]
    assert [kern for _, kern in decisions] == [want for want, _ in decisions]
    assert {want for want, _ in decisions} == {True, False}


@pytest.mark.parametrize("clipped", [False, True])
def test_measurement_covariance_is_the_numpy_formulation_bit_for_bit(clipped):
    from robotnav.perception.clusters import Cluster
    from robotnav.perception.tracking import _meas_cov

    rng = np.random.default_rng(3)
    p = PerceptionParams()
    for _ in range(50):
        a = rng.uniform(-math.pi, math.pi)
        c = Cluster(centre=rng.uniform(-3, 3, 2), radius=0.2, count=8, centroid=np.zeros(2), dt=-0.05,
                    range_m=float(rng.uniform(0.2, 8.0)), los=np.array([math.cos(a), math.sin(a)]),
                    clipped=clipped)
        assert np.array_equal(_meas_cov(c, p), ref.meas_cov(c, p))


@pytest.mark.parametrize("seed", range(6))
def test_merged_clusters_and_free_tracks_are_the_numpy_formulation(seed):
    """Clusters holding two or more confirmed tracks' centres (two walkers seen as one) and the
    tracks outside them, on crowded random scenes where such clusters occur."""
    rng = np.random.default_rng(seed)
    found = 0
    for _ in range(40):
        T, C = rng.integers(1, 7), rng.integers(1, 6)
        X = np.column_stack([rng.uniform(0, 1.5, (T, 2)), rng.normal(size=(T, 2))])
        Z, radius = rng.uniform(0, 1.5, (C, 2)), rng.uniform(0.1, 0.6, C)
        confirmed = rng.random(T) < 0.7
        many, free = k.merged(X, Z, radius, confirmed)
        want_many, want_free = ref.merged(X, Z, radius, confirmed)
        assert np.array_equal(many, want_many) and np.array_equal(free, want_free)
        found += int(many.any())
    assert found > 0
