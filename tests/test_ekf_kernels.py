"""The EKF's compiled prediction against its numpy reference (robotnav.localization.ekf)."""

import numpy as np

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
