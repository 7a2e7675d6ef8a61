"""The calibration's interval methods against linear least squares, where the answer is known."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import linregress
from scipy.stats import t as student_t

from poe.calibrate.mechanics import robust_residual_scale, sandwich_covariance, scaled_intervals


def _line(n=30, seed=0, sigma=0.05):
    rng = np.random.default_rng(seed)
    x = rng.uniform(0, 1, n)
    y = 0.3 + 0.4 * x + sigma * rng.standard_normal(n)
    X = np.stack([np.ones(n), x], axis=1)
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    return x, y, X, beta, X @ beta - y          # residual r(beta) = X beta - y, Jacobian X


def test_fisher_interval_is_the_textbook_interval():
    x, y, X, beta, r = _line()
    iv = scaled_intervals(beta, X, r, np.arange(len(r)), method="fisher")
    lr = linregress(x, y)                        # scipy's own standard errors (independent implementation)
    q = student_t.ppf(0.975, len(x) - 2)
    want = np.array([[lr.intercept - q * lr.intercept_stderr, lr.intercept + q * lr.intercept_stderr],
                     [lr.slope - q * lr.stderr, lr.slope + q * lr.stderr]])
    np.testing.assert_allclose(iv, want, rtol=1e-10)


def test_sandwich_with_one_row_per_cluster_is_hc1():
    # White's heteroscedasticity-consistent covariance with the n / (n - p) factor, written out
    _, _, X, _, r = _line(n=40, seed=3)
    cov, G = sandwich_covariance(X, r, np.arange(len(r)))
    A = np.linalg.inv(X.T @ X)
    hc1 = len(r) / (len(r) - 2) * A @ (X.T * r**2) @ X @ A
    assert G == 40
    np.testing.assert_allclose(cov, hc1, rtol=1e-10)


def _coverage(method, clusters, reps=300):
    """Share of 95 % intervals covering the truth with a random effect per cluster (correlated rows)."""
    rng = np.random.default_rng(1)
    hits = 0
    for _ in range(reps):
        g = np.repeat(np.arange(clusters), 8)
        x = rng.uniform(0, 1, len(g)) + rng.standard_normal(clusters)[g]     # the regressor also clustered
        e = 0.1 * rng.standard_normal(clusters)[g] + 0.02 * rng.standard_normal(len(g))
        X = np.stack([np.ones(len(g)), x], axis=1)
        y = X @ np.array([0.5, 0.5]) + e
        beta, *_ = np.linalg.lstsq(X, y, rcond=None)
        iv = scaled_intervals(beta, X, X @ beta - y, g, method=method)
        hits += iv[1, 0] <= 0.5 <= iv[1, 1]
    return hits / reps


def test_cluster_interval_covers_where_fisher_does_not():
    # 300 draws: a 95 % interval's coverage lies in [0.92, 0.98] with probability ~0.99 (binomial sd 0.0126)
    assert 0.91 <= _coverage("cluster", 20) <= 0.99
    assert _coverage("fisher", 20) < 0.8         # rows within a cluster are correlated: far too narrow


def test_wider_is_the_union_of_cluster_and_fisher():
    _, _, X, beta, r = _line(n=40, seed=2)
    g = np.repeat(np.arange(8), 5)
    w, c, f = (scaled_intervals(beta, X, r, g, method=m) for m in ("wider", "cluster", "fisher"))
    np.testing.assert_allclose(w, np.stack([np.minimum(c[:, 0], f[:, 0]), np.maximum(c[:, 1], f[:, 1])], axis=1))


def test_bootstrap_interval_matches_the_sandwich_on_many_clusters():
    _, _, X, beta, r = _line(n=400, seed=5)
    g = np.arange(len(r))
    boot = scaled_intervals(beta, X, r, g, method="bootstrap", n_boot=2000)
    sand = scaled_intervals(beta, X, r, g, method="cluster")
    np.testing.assert_allclose(boot[:, 1] - boot[:, 0], sand[:, 1] - sand[:, 0], rtol=0.1)


def test_robust_scale_gives_the_soft_l1_gradient():
    from scipy.optimize import least_squares

    rng = np.random.default_rng(0)
    X = np.stack([np.ones(50), rng.uniform(0, 1, 50)], axis=1)
    y = X @ [0.2, 0.7] + 0.05 * rng.standard_normal(50)
    y[:3] += 2.0                                  # outliers: the loss down-weights them
    res = least_squares(lambda b: X @ b - y, [0.0, 0.0], loss="soft_l1", f_scale=0.1, max_nfev=3)
    fs = res.fun * robust_residual_scale(res.fun, "soft_l1", 0.1)
    rho1 = (1 + (res.fun / 0.1) ** 2) ** -0.5
    np.testing.assert_allclose(res.jac.T @ fs, X.T @ (rho1 * res.fun), rtol=1e-6, atol=1e-12)


def test_interval_argument_errors():
    _, _, X, beta, r = _line()
    with pytest.raises(ValueError, match=r"method: expected one of \['cluster', 'fisher', 'wider', 'bootstrap'\], got 'x'"):
        scaled_intervals(beta, X, r, np.arange(len(r)), method="x")
    with pytest.raises(ValueError, match=r"groups: expected shape \(rows,\) = \(30,\), got \(29,\)"):
        scaled_intervals(beta, X, r, np.arange(29))
    with pytest.raises(ValueError, match=r"jacobian: expected shape \(rows, p\) = \(30, 2\), got \(30, 3\)"):
        scaled_intervals(beta, np.ones((30, 3)), r, np.arange(30))


def test_replay_tolerance_only_tightens_the_replays():
    from poe.calibrate import CalibrateConfig
    from poe.calibrate.replay import replay_config
    from poe.config import config_to_dict
    from poe.sim.config import SimConfig

    cfg = SimConfig()
    assert replay_config(cfg, 1.0) is cfg
    tight = replay_config(cfg, 0.1)
    assert (tight.fem.tol_force, tight.fem.tol_length) == pytest.approx((0.1 * cfg.fem.tol_force, 0.1 * cfg.fem.tol_length))
    assert tight.fem.youngs_modulus == cfg.fem.youngs_modulus and cfg.fem.tol_force == 2e-3   # the input is unchanged
    with pytest.raises(ValueError, match=r"tolerance: expected > 0, got 0"):
        replay_config(cfg, 0)
    assert "replay_tolerance" not in config_to_dict(CalibrateConfig())       # opt-in: hashes stay put
    assert config_to_dict(CalibrateConfig(replay_tolerance=0.1))["replay_tolerance"] == 0.1
