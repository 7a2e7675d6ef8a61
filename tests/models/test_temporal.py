"""Temporal filters on key points: analytic constant-velocity tracks and naive implementations."""

import numpy as np
import pytest

from poe.models.temporal import ConstantVelocityKalman, ExponentialSmoother


def _naive_kalman(zs, ts, q, r, v0):
    """A plain full-state Kalman filter (state [x_1..x_d, v_1..v_d], dense matrices)."""
    d = zs.shape[1]
    I = np.eye(d)
    x = np.concatenate([zs[0], np.zeros(d)])
    P = np.block([[r * I, 0 * I], [0 * I, v0 * I]])
    H = np.hstack([I, 0 * I])
    out = [zs[0]]
    for k in range(1, len(zs)):
        dt = ts[k] - ts[k - 1]
        F = np.block([[I, dt * I], [0 * I, I]])
        Q = q * np.block([[dt**3 / 3 * I, dt**2 / 2 * I], [dt**2 / 2 * I, dt * I]])
        x = F @ x
        P = F @ P @ F.T + Q
        S = H @ P @ H.T + r * I
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ (zs[k] - H @ x)
        P = (np.eye(2 * d) - K @ H) @ P
        out.append(x[:d])
    return np.array(out)


def test_kalman_matches_naive_dense_filter():
    rng = np.random.default_rng(0)
    ts = np.cumsum(rng.uniform(0.005, 0.02, 40))
    zs = rng.normal(0, 3, (40, 4)) + np.outer(ts, [10, -5, 0, 30])
    kf = ConstantVelocityKalman(4, accel_std=50.0, meas_std=2.0, init_vel_std=10.0)
    np.testing.assert_allclose(kf.filter(zs, ts), _naive_kalman(zs, ts, 50.0**2, 4.0, 100.0), atol=1e-9)


def test_kalman_locks_onto_constant_velocity_track():
    ts = np.arange(200) * 0.01
    truth = np.outer(ts, [40.0, -20.0, 5.0]) + [1.0, 2.0, 3.0]       # mm, mm/s
    kf = ConstantVelocityKalman(3, accel_std=1.0, meas_std=1.0, init_vel_std=100.0)
    out = kf.filter(truth, ts)
    np.testing.assert_allclose(out[-1], truth[-1], atol=1e-3)       # noise-free: no lag once locked on
    np.testing.assert_allclose(kf.velocity, [40.0, -20.0, 5.0], atol=1e-2)


def test_kalman_reduces_noise_and_skips_nan():
    rng = np.random.default_rng(1)
    ts = np.arange(500) * 0.01
    truth = np.outer(ts, [20.0, 0.0])
    zs = truth + rng.normal(0, 2.0, truth.shape)
    zs[100, 1] = np.nan
    out = ConstantVelocityKalman(2, accel_std=5.0, meas_std=2.0).filter(zs, ts)
    assert np.all(np.isfinite(out))
    assert np.sqrt(np.mean((out[50:] - truth[50:]) ** 2)) < 0.5 * 2.0


def test_kalman_validation():
    kf = ConstantVelocityKalman(2)
    with pytest.raises(ValueError, match=r"z: expected shape \(2,\), got \(3,\)"):
        kf.step(np.zeros(3), 0.0)
    kf.step(np.zeros(2), 0.0)
    with pytest.raises(ValueError, match="t: expected increasing times"):
        kf.step(np.zeros(2), 0.0)


def test_exponential_smoother_matches_loop():
    rng = np.random.default_rng(2)
    zs = rng.normal(size=(30, 5))
    y, ref = zs[0].copy(), [zs[0]]
    for z in zs[1:]:
        y = 0.3 * z + 0.7 * y
        ref.append(y)
    np.testing.assert_allclose(ExponentialSmoother(0.3).filter(zs), np.array(ref), atol=1e-12)
