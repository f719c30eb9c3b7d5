"""The EKF's compiled prediction against its numpy reference (robotnav.localization.ekf)."""

import copy

import numpy as np
import pytest

from robotnav.localization import _ekf_kernels as k
from robotnav.localization.ekf import N_STATE, ProcessNoise, process_noise, propagate


def test_the_compiled_prediction_equals_the_motion_model_and_its_process_noise():
    rng = np.random.default_rng(3)
    noise = ProcessNoise(accel_std_mps2=0.8, alpha_std_radps2=2.0, gyro_bias_walk_radps=1e-3,
                         pose_walk_m=1e-3, yaw_walk_rad=1e-3)
    for _ in range(200):
        x = rng.normal(size=N_STATE) * np.array([3, 3, 3, 0.5, 0.4, 1.5, 0.01])
        A = rng.normal(size=(N_STATE, N_STATE)) * 0.1
        P = A @ A.T + 1e-4 * np.eye(N_STATE)
        dt = float(rng.uniform(1e-3, 0.2))
        xn, F, c, s = propagate(x, dt)
        Pn = F @ P @ F.T + process_noise(noise, dt, c, s)
        kx, kP, finite = k.predict(x, P, dt, noise.accel_std_mps2, noise.alpha_std_radps2,
                                   noise.gyro_bias_walk_radps, noise.pose_walk_m, noise.yaw_walk_rad)
        assert finite
        assert np.allclose(kx, xn, rtol=1e-12, atol=1e-12)
        assert np.allclose(kP, 0.5 * (Pn + Pn.T), rtol=1e-10, atol=1e-14)


def test_the_compiled_update_equals_filterpys_kalman_update_and_gates_on_its_distance():
    from filterpy.kalman import update as kf_update

    rng = np.random.default_rng(5)
    for m in (1, 2, 3):
        for _ in range(100):
            x = rng.normal(size=N_STATE) * 0.5
            A = rng.normal(size=(N_STATE, N_STATE)) * 0.1
            P = A @ A.T + 1e-3 * np.eye(N_STATE)
            H = np.zeros((m, N_STATE))
            H[np.arange(m), rng.choice(N_STATE, m, replace=False)] = 1.0
            B = rng.normal(size=(m, m)) * 0.05
            R = B @ B.T + 1e-3 * np.eye(m)
            z = H @ x + rng.normal(size=m) * 0.1
            status, d2, kx, kP = k.update(x, P, H, z, R, -1, -1.0)
            assert status in (k.FUSED, k.NOT_PD)
            fx, fP, _, _, S, _ = kf_update(x, P, z, R, H, return_all=True)
            fx = fx.copy()
            fx[2] = np.remainder(fx[2] + np.pi, 2 * np.pi) - np.pi  # the kernel wraps the yaw
            y = z - H @ x
            assert np.isclose(d2, float(y @ np.linalg.solve(S, y)), rtol=1e-10)
            assert np.allclose(kx, fx, rtol=1e-10, atol=1e-12)
            assert np.allclose(kP, fP, rtol=1e-9, atol=1e-13)
            gated = k.update(x, P, H, z, R, -1, 0.5 * d2)
            assert gated[0] == k.GATED and gated[2] is x and gated[3] is P


def _joseph_update(x, P, H, z, R, angle_index):
    """The Kalman update in numpy (Joseph form, as filterpy's): the compiled update's reference."""
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    y = z - H @ x
    if angle_index >= 0:
        y[angle_index] = k.wrap(y[angle_index])
    xn = x + K @ y
    xn[2] = k.wrap(xn[2])
    A = np.eye(len(x)) - K @ H
    Pn = A @ P @ A.T + K @ R @ K.T
    return xn, 0.5 * (Pn + Pn.T), float(y @ np.linalg.solve(S, y))


def test_the_compiled_update_equals_the_joseph_form_for_scalar_and_vector_measurements():
    import pytest

    from robotnav.localization.ekf import GYRO, ODOM, POSE, YAW_ONLY

    rng = np.random.default_rng(5)
    for model in (GYRO, YAW_ONLY, ODOM, POSE):
        m = model.dim
        ai = -1 if model.angle_index is None else model.angle_index
        for _ in range(100):
            x = rng.normal(size=N_STATE)
            A = rng.normal(size=(N_STATE, N_STATE)) * 0.1
            P = A @ A.T + 1e-4 * np.eye(N_STATE)
            z = rng.normal(size=m)
            B = rng.normal(size=(m, m)) * 0.05
            R = B @ B.T + 1e-4 * np.eye(m)
            status, d2, kx, kP = k.update(x, P, model.H, z, R, ai, -1.0)
            xn, Pn, d2_ref = _joseph_update(x, P, model.H, z, R, ai)
            assert status == k.FUSED
            assert np.allclose(kx, xn, rtol=1e-12, atol=1e-12)
            assert np.allclose(kP, Pn, rtol=1e-10, atol=1e-14)
            assert abs(d2 - d2_ref) <= 1e-10 * max(1.0, d2_ref)
    with pytest.raises(np.linalg.LinAlgError):  # a singular innovation covariance, scalar or not
        k.update(np.zeros(N_STATE), np.zeros((N_STATE, N_STATE)), GYRO.H, np.zeros(1), np.zeros((1, 1)), -1, -1.0)
    with pytest.raises(np.linalg.LinAlgError):
        k.update(np.zeros(N_STATE), np.zeros((N_STATE, N_STATE)), ODOM.H, np.zeros(3), np.zeros((3, 3)), -1, -1.0)


def _two_calls(ekf, dt, z, model, R, rel, threshold):
    """What the localiser did before predict_and_update: predict_dt (a failure keeps the state),
    the wheel's relative noise from the predicted twist, then gated_update (a failure keeps the
    predicted state). Returns (predicted, fused, failed) as predict_and_update does."""
    predicted = 0
    if dt > 0.0:
        x0, P0 = ekf.x, ekf.P
        try:
            ekf.predict_dt(dt)
            predicted = 1
        except np.linalg.LinAlgError:
            ekf.x, ekf.P, predicted = x0, P0, -1
    if rel is not None:
        std = R + rel * np.abs(ekf.x[3:6])
        R = np.diag(std * std)
    x1, P1 = ekf.x, ekf.P
    try:
        fused, _ = ekf.gated_update(z, model, R, threshold)
        return predicted, fused, False
    except np.linalg.LinAlgError:
        ekf.x, ekf.P = x1, P1
        return predicted, False, True


def test_predict_and_update_is_the_prediction_then_the_update_bit_for_bit():
    """One compiled call against the two it replaced, on every measurement model, with and without
    the gate, the wheel's relative noise, no time step, a prediction that overflows and an update
    whose covariance does not come out finite; and a singular innovation raises before the filter
    changes, as the update alone does."""
    from robotnav.localization.ekf import GYRO, ODOM, POSE, YAW_ONLY, MecanumEKF

    rng = np.random.default_rng(11)
    noise = ProcessNoise(accel_std_mps2=0.8, alpha_std_radps2=2.0, gyro_bias_walk_radps=1e-3,
                         pose_walk_m=1e-3, yaw_walk_rad=1e-3)
    outcomes = set()
    for i in range(400):
        ekf = MecanumEKF(noise)
        ekf.x = rng.normal(size=N_STATE) * np.array([3, 3, 3, 0.5, 0.4, 1.5, 0.01])
        A = rng.normal(size=(N_STATE, N_STATE)) * 0.1
        ekf.P = A @ A.T + 1e-4 * np.eye(N_STATE)
        model = (ODOM, GYRO, YAW_ONLY, POSE)[i % 4]
        m = model.dim
        z = model.H @ ekf.x + rng.normal(size=m) * rng.choice([0.01, 3.0])
        rel = 0.05 if model is ODOM and i % 8 == 0 else None
        R = rng.uniform(0.01, 0.2, m) if rel is not None else np.diag(rng.uniform(1e-4, 0.05, m))
        dt = float(rng.choice([0.0, -0.01, rng.uniform(1e-3, 0.1)]))
        threshold = None if i % 3 == 0 else 9.0
        if i % 50 == 7:
            ekf.x = ekf.x.copy()
            ekf.x[3] = 1e308  # the prediction overflows
        if i % 50 == 13:
            z = z * np.inf  # the update does not come out finite
        other = copy.deepcopy(ekf)
        got = ekf.predict_and_update(dt, z, model, R, rel, threshold)
        want = _two_calls(other, dt, z, model, R, rel, threshold)
        assert got == want, i
        assert np.array_equal(ekf.x, other.x, equal_nan=True) and np.array_equal(ekf.P, other.P, equal_nan=True), i
        assert ekf.repairs == other.repairs
        outcomes.add((got[0], got[1], got[2]))
    assert {(1, True, False), (1, False, False), (0, True, False), (-1, True, False)} <= outcomes
    assert any(o[2] for o in outcomes)  # an update that failed
    ekf = MecanumEKF(noise)
    ekf.P = np.zeros((N_STATE, N_STATE))
    x0 = ekf.x
    with pytest.raises(np.linalg.LinAlgError):
        ekf.predict_and_update(0.0, np.zeros(3), POSE, np.zeros((3, 3)), None, None)
    assert ekf.x is x0
