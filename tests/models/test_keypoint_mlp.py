import numpy as np
import pytest

from poe.models import KeypointMLPConfig, TrainConfig
from poe.models.keypoint_mlp import KeypointRegressor

TRAIN = TrainConfig(epochs=80, batch_size=64, lr=3e-3, patience=80, progress=False, device="cpu")


def _linear_problem(n, d=12, k=7, seed=0):
    rng = np.random.default_rng(seed)
    W = rng.normal(size=(d, 3 * k))
    x = rng.normal(size=(n, d)).astype(np.float32) * 3 + 5  # not standardised on purpose
    y = (x @ W).reshape(n, k, 3) + 2.0
    return x, y


def test_mlp_fits_a_linear_map_and_ignores_hidden_markers():
    x, y = _linear_problem(400)
    rng = np.random.default_rng(1)
    vis = rng.random(y.shape[:2]) > 0.3
    y_corrupt = y.copy()
    y_corrupt[~vis] = 1e4  # values of hidden markers must not matter
    reg = KeypointRegressor(12, 7, KeypointMLPConfig(hidden=(256,)))
    info = reg.fit(x[:320], y_corrupt[:320], vis[:320], x[320:], y_corrupt[320:], vis[320:], TRAIN)
    pred = reg.predict(x[320:])
    err = pred - y[320:]
    r2 = 1 - (err**2).sum() / ((y[320:] - y[320:].mean(0)) ** 2).sum()
    assert r2 > 0.99, r2
    assert info["val_rmse_mm"] == pytest.approx(np.sqrt((err[vis[320:]] ** 2).mean()), rel=0.05)


def test_predict_one_matches_batch_and_state_round_trip():
    x, y = _linear_problem(80)
    vis = np.ones(y.shape[:2], bool)
    reg = KeypointRegressor(12, 7, KeypointMLPConfig(hidden=(32,)))
    reg.fit(x[:60], y[:60], vis[:60], x[60:], y[60:], vis[60:], TrainConfig(epochs=3, progress=False, device="cpu"))
    np.testing.assert_allclose(reg.predict_one(x[3]), reg.predict(x[3:4])[0], rtol=1e-6)
    other = KeypointRegressor(12, 7, KeypointMLPConfig(hidden=(32,)))
    other.load_state_dict(reg.state_dict("p."), "p.")
    np.testing.assert_array_equal(other.predict(x), reg.predict(x))
    wrong = KeypointRegressor(12, 7, KeypointMLPConfig(hidden=(16,)))
    with pytest.raises(ValueError, match="does not match the key-point MLP"):
        wrong.load_state_dict(reg.state_dict())


def test_shape_errors():
    reg = KeypointRegressor(12, 7, KeypointMLPConfig())
    with pytest.raises(ValueError, match=r"features: expected shape \(k, 12\), got \(3, 11\)"):
        reg.predict(np.zeros((3, 11)))
    x, y = _linear_problem(10)
    with pytest.raises(ValueError, match="no key point is visible"):
        reg.fit(x, y, np.zeros((10, 7), bool), x, y, np.zeros((10, 7), bool), TRAIN)
    with pytest.raises(ValueError, match=r"displacements: expected shape \(10, 7, 3\), got \(10, 6, 3\)"):
        reg.fit(x, y[:, :6], np.ones((10, 7), bool), x, y, np.ones((10, 7), bool), TRAIN)
