"""The tracker's Kalman steps (robotnav.perception.kalman) are filterpy's, bit for bit."""

import numpy as np
from filterpy.kalman import KalmanFilter
from filterpy.kalman import predict as fp_predict
from filterpy.kalman import update as fp_update

from robotnav.perception import kalman


def _case(rng):
    x = rng.normal(size=4)
    A = rng.normal(size=(4, 4))
    P = A @ A.T + 0.01 * np.eye(4)
    dt = float(rng.uniform(0.01, 0.5))
    F = np.eye(4)
    F[0, 2] = F[1, 3] = dt
    B = rng.normal(size=(4, 4)) * 0.1
    Q = B @ B.T
    H = np.zeros((2, 4))
    H[0, 0] = H[1, 1] = 1.0
    C = rng.normal(size=(2, 2)) * 0.1
    R = C @ C.T + 1e-3 * np.eye(2)
    z = H @ x + rng.normal(size=2)
    return x, P, F, Q, H, R, z


def test_the_functions_give_filterpys_results_exactly():
    rng = np.random.default_rng(11)
    for _ in range(300):
        x, P, F, Q, H, R, z = _case(rng)
        for ours, theirs in ((kalman.predict(x, P, F, Q), fp_predict(x, P, F, Q)),
                             (kalman.update(x, P, z, R, H), fp_update(x, P, z, R, H))):
            assert np.array_equal(ours[0], theirs[0]) and np.array_equal(ours[1], theirs[1])


def test_the_filter_object_follows_filterpys_kalman_filter_exactly():
    rng = np.random.default_rng(12)
    x, P, F, Q, H, R, z = _case(rng)
    ref = KalmanFilter(dim_x=4, dim_z=2)
    ref.x, ref.P, ref.H, ref.R = x.copy(), P.copy(), H.copy(), R.copy()
    ours = kalman.LinearKF(x.copy(), P.copy(), H.copy(), R.copy())
    for i in range(200):
        _, _, F, Q, _, R2, _ = _case(rng)
        ref.predict(F=F, Q=Q)
        ours.predict(F, Q)
        z = H @ ref.x + rng.normal(size=2) * 0.3
        if i % 3 == 1:
            ref.update(z, R=R2)
            ours.update(z, R2)
        elif i % 3 == 2:
            H2 = np.zeros((2, 4))
            H2[0, 0] = H2[1, 1] = 1.0
            H2[0, 2] = 0.1 * i % 1.0
            ref.update(z, R=R2, H=H2)
            ours.update(z, R2, H2)
        else:
            ref.update(z)
            ours.update(z)
        assert np.array_equal(ours.x, ref.x) and np.array_equal(ours.P, ref.P)
