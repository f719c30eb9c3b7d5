"""The linear Kalman filter's predict and update steps the tracker uses, in filterpy's arithmetic.

The tracker's filter is filterpy's ``KalmanFilter`` and its ``predict`` / ``update`` functions in
every operation and their order (the Joseph form for the update): tests/test_kalman_steps.py
checks the results are bit for bit filterpy's. They are written out here because importing
``filterpy.kalman`` imports its whole package, and with it ``scipy.stats`` (filterpy's
log-likelihood helpers): ~0.75 s of the robot's start and ~45 MB here, several seconds and a
twentieth of a Pi 3B+'s memory there, for four matrix products.
"""

from __future__ import annotations

import numpy as np


def predict(x: np.ndarray, P: np.ndarray, F: np.ndarray, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``x' = F x``, ``P' = F P F^T + Q`` (filterpy's ``predict``)."""
    return F @ x, (F @ P) @ F.T + Q


def update(x: np.ndarray, P: np.ndarray, z: np.ndarray, R: np.ndarray,
           H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fuse ``z = H x`` with noise ``R``; the Joseph form (filterpy's ``update``)."""
    y = np.atleast_1d(z) - np.atleast_1d(H @ x)
    S = (H @ P) @ H.T + R
    K = (P @ H.T) @ np.linalg.inv(S)
    x = x + K @ y
    I_KH = np.eye(x.shape[0]) - K @ H
    return x, (I_KH @ P) @ I_KH.T + (K @ R) @ K.T


class LinearKF:
    """A state ``x`` and covariance ``P`` with filterpy's ``KalmanFilter.predict`` / ``update``."""

    __slots__ = ("x", "P", "H", "R")

    def __init__(self, x: np.ndarray, P: np.ndarray, H: np.ndarray, R: np.ndarray) -> None:
        self.x, self.P, self.H, self.R = x, P, H, R

    def predict(self, F: np.ndarray, Q: np.ndarray) -> None:
        self.x = F @ self.x
        self.P = (F @ self.P) @ F.T + Q

    def update(self, z: np.ndarray, R: np.ndarray | None = None, H: np.ndarray | None = None) -> None:
        """Fuse ``z = H x`` (noise ``R`` and model ``H``, else the filter's own)."""
        R = self.R if R is None else R
        H = self.H if H is None else H
        y = np.atleast_1d(z) - H @ self.x
        PHT = self.P @ H.T
        K = PHT @ np.linalg.inv(H @ PHT + R)
        self.x = self.x + K @ y
        I_KH = np.eye(self.x.shape[0]) - K @ H
        self.P = (I_KH @ self.P) @ I_KH.T + (K @ R) @ K.T
