"""Temporal models over a stream of key-point estimates: a constant-velocity Kalman filter and
exponential smoothing (causal: each output uses the frames up to and including its own).

POE-M estimates the 7 key points from every short window independently; consecutive windows of a
moving finger are strongly correlated, so a filter over time trades a little lag for less noise::

    kf = ConstantVelocityKalman(dim=21, accel_std=2000.0, meas_std=3.0)
    for t, kp in frames:                       # kp (7, 3) mm from POE-M, t in s
        smooth = kf.step(kp.ravel(), t).reshape(7, 3)

The Kalman filter runs one independent 2-state (position, velocity) filter per coordinate with the
white-noise-acceleration model (process noise spectral density ``accel_std^2``, mm^2/s^3)::

    F = [[1, dt], [0, 1]],  Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]],  H = [1, 0],  R = meas_std^2

:attr:`ConstantVelocityKalman.velocity` is the filtered velocity (mm/s), which ``poe-live`` uses to
extrapolate the ARAP warm start. NaN measurements (a key point the model does not predict) skip the
update for those coordinates.
"""

from __future__ import annotations

import numpy as np

from ..validation import check_float

__all__ = ["ConstantVelocityKalman", "ExponentialSmoother"]


class ConstantVelocityKalman:
    """Independent constant-velocity Kalman filters for ``dim`` coordinates.

    Parameters
    ----------
    dim : int
    accel_std : float
        Square root of the white-acceleration spectral density (mm / s^1.5); larger follows faster.
    meas_std : float
        Measurement noise (mm, std) of one key-point coordinate.
    init_vel_std : float
        Prior std of the velocity at the first frame (mm/s).

    Attributes
    ----------
    x : (dim,) float64
        Filtered positions (None before the first frame).
    velocity : (dim,) float64
    P : (dim, 2, 2) float64
        Covariances of (position, velocity) per coordinate.
    """

    def __init__(self, dim: int, accel_std: float = 2000.0, meas_std: float = 3.0, init_vel_std: float = 100.0):
        if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)) or dim < 1:
            raise ValueError(f"dim: expected a positive integer, got {dim!r}")
        self.dim = int(dim)
        self.q = check_float("accel_std", accel_std, minimum=0.0, strict=False) ** 2
        self.r = check_float("meas_std", meas_std) ** 2
        self.init_vel_var = check_float("init_vel_std", init_vel_std, minimum=0.0, strict=False) ** 2
        self.reset()

    def reset(self) -> None:
        """Forget the track (the next frame initialises it)."""
        self.x: np.ndarray | None = None
        self.velocity: np.ndarray | None = None
        self.P: np.ndarray | None = None
        self.time: float | None = None

    def predict(self, dt: float) -> None:
        """Advance the state by ``dt`` (s) without a measurement."""
        if self.x is None:
            raise ValueError("predict: the filter has no state yet; call step() with a first measurement")
        F = np.array([[1.0, dt], [0.0, 1.0]])
        Q = self.q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        self.x = self.x + dt * self.velocity
        self.P = F @ self.P @ F.T + Q

    def update(self, z: np.ndarray) -> None:
        """Fold in measurement ``z`` (dim,) (NaN entries are skipped)."""
        z = np.asarray(z, dtype=np.float64)
        ok = np.isfinite(z)
        S = self.P[:, 0, 0] + self.r
        K = self.P[:, :, 0] / S[:, None]                      # (dim, 2)
        innov = np.where(ok, z - self.x, 0.0)
        self.x = self.x + K[:, 0] * innov
        self.velocity = self.velocity + K[:, 1] * innov
        # P <- (I - K H) P, per coordinate; unchanged where the measurement is missing
        newP = self.P - K[:, :, None] * self.P[:, None, 0, :]
        self.P = np.where(ok[:, None, None], newP, self.P)

    def step(self, z, t: float) -> np.ndarray:
        """The filtered positions (dim,) after measurement ``z`` (dim,) taken at time ``t`` (s)."""
        z = np.asarray(z, dtype=np.float64).reshape(-1)
        if z.shape != (self.dim,):
            raise ValueError(f"z: expected shape ({self.dim},), got {z.shape}")
        t = float(t)
        if self.x is None:
            self.x = np.where(np.isfinite(z), z, 0.0)
            self.velocity = np.zeros(self.dim)
            self.P = np.tile(np.diag([self.r, self.init_vel_var]), (self.dim, 1, 1))
            self.time = t
            return np.where(np.isfinite(z), self.x, np.nan)
        dt = t - self.time
        if not dt > 0:
            raise ValueError(f"t: expected increasing times, got {t} after {self.time}")
        self.predict(dt)
        self.update(z)
        self.time = t
        return self.x.copy()

    def filter(self, zs, ts) -> np.ndarray:
        """Filtered positions (k, dim) of measurements ``zs`` (k, dim) at times ``ts`` (k,), from a reset."""
        self.reset()
        return np.stack([self.step(z, t) for z, t in zip(np.asarray(zs, np.float64), ts)])


class ExponentialSmoother:
    """``y_k = alpha z_k + (1 - alpha) y_{k-1}`` (``y_0 = z_0``): the simplest causal smoother.

    NaN entries of ``z`` keep the previous value.
    """

    def __init__(self, alpha: float = 0.5):
        self.alpha = check_float("alpha", alpha, maximum=1.0)
        self.reset()

    def reset(self) -> None:
        self.y: np.ndarray | None = None

    def step(self, z, t: float | None = None) -> np.ndarray:
        z = np.asarray(z, dtype=np.float64)
        if self.y is None:
            self.y = z.copy()
        else:
            self.y = np.where(np.isfinite(z), self.alpha * z + (1 - self.alpha) * self.y, self.y)
        return self.y.copy()

    def filter(self, zs, ts=None) -> np.ndarray:
        self.reset()
        return np.stack([self.step(z) for z in np.asarray(zs, np.float64)])
