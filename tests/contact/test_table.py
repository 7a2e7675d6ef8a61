"""The contact table: metrics against oracles, bootstrap intervals, and one small end-to-end run."""

from __future__ import annotations

import json
import types

import numpy as np
import pytest

from poe.contact.table import (
    ContactTableSection,
    _score,
    auroc,
    bootstrap_metrics,
    contact_metrics,
)
from poe.contact import ContactPrediction
from poe.contact.surface import ContactTargets

from .test_estimator import auroc as naive_auroc
from .test_estimator import make_contact_dataset


def test_auroc_matches_pair_counting_with_ties():
    rng = np.random.default_rng(0)
    s = rng.integers(0, 5, 300).astype(float)  # many ties
    y = rng.random(300) < 0.3
    assert auroc(s, y) == pytest.approx(naive_auroc(s, y), abs=1e-12)
    assert auroc(y.astype(float), y) == 1.0 and auroc(-y.astype(float), y) == 0.0
    assert np.isnan(auroc(s, np.zeros(300, bool)))


def test_metrics_by_hand():
    label = np.array([1, 1, 1, 0, 0], bool)
    pred = np.array([1, 1, 0, 1, 0], bool)          # tp 2, fp 1, fn 1: F1 = 4 / 6
    loc = np.array([1.0, 3.0, 11.0, 99.0, 99.0])    # non-contacts must not count
    m = contact_metrics(np.array([0.9, 0.8, 0.1, 0.7, 0.2]), pred, label, loc, np.array([1.0, 2.0, 3.0, 50, 50]))
    assert m["f1"] == pytest.approx(2 / 3)
    assert m["loc_median_mm"] == 3.0 and m["loc_p90_mm"] == pytest.approx(3.0 + 0.8 * 8.0)
    assert m["depth_mae_mm"] == 2.0 and m["force_mae_n"] is None
    assert m["auroc"] == pytest.approx(4 / 6)       # pairs: 0.9, 0.8 beat both; 0.1 beats none


def test_localisation_error_is_euclidean_on_the_rest_surface_by_hand(finger):
    """Truth at azimuth 0, prediction at azimuth 90 deg, same height z = 50 mm: the error is the chord
    r * sqrt(2) (Euclidean), not the arc r * pi / 2 (geodesic)."""
    r = float(finger.outer_radius(50.0))
    truth_loc = np.array([[r, 0.0, 50.0], [np.nan] * 3])
    pred_loc = np.array([[0.0, r, 50.0], [0.0, r, 50.0]])
    pred = ContactPrediction(probability=np.array([0.9, 0.2]), contact=np.array([True, False]), location=pred_loc,
                             height=pred_loc[:, 2], azimuth=np.array([90.0, 90.0]), depth=np.array([2.0, 0.5]),
                             force=None)
    est = types.SimpleNamespace(predict_dataset=lambda ds, idx: pred, threshold=0.5)
    truth = ContactTargets([True, False], truth_loc, [3.0, 0.0], None, "nearest")
    ds = types.SimpleNamespace(trajectory=np.array([0, 1]))
    sec = ContactTableSection(n_bootstrap=0)
    m, err = _score(est, ds, np.array([0, 1]), truth, sec, 0)
    assert m["loc_median_mm"] == pytest.approx(r * np.sqrt(2))
    assert np.isnan(err[1]) and m["depth_mae_mm"] == pytest.approx(1.0) and m["f1"] == 1.0


def test_bootstrap_intervals_are_seeded_and_bracket_the_estimate():
    rng = np.random.default_rng(1)
    n = 120
    label = rng.random(n) < 0.4
    prob = np.clip(0.5 * label + rng.normal(0.25, 0.2, n), 0, 1)
    arrays = {"probability": prob, "predicted": prob > 0.5, "label": label, "loc_error": rng.gamma(2, 3, n),
              "depth_error": rng.gamma(2, 1, n), "force_error": None}
    groups = np.arange(n) // 4
    a = bootstrap_metrics(arrays, groups, 300, 0.95, seed=7)
    assert a == bootstrap_metrics(arrays, groups, 300, 0.95, seed=7)
    assert a != bootstrap_metrics(arrays, groups, 300, 0.95, seed=8)
    point = contact_metrics(**arrays)
    for k in ("auroc", "f1", "loc_median_mm", "loc_p90_mm", "depth_mae_mm"):
        assert a[k][0] <= point[k] <= a[k][1], k
    assert a["force_mae_n"] is None
    wide = bootstrap_metrics(arrays, groups, 300, 0.99, seed=7)
    assert wide["auroc"][0] <= a["auroc"][0] and wide["auroc"][1] >= a["auroc"][1]


def test_mic_columns_equal_features_computed_without_the_mic(tmp_path):
    from poe.data import open_dataset
    from poe.contact.table import mic_columns
    from poe.contact import ContactConfig, ContactEstimator

    path = tmp_path / "c.h5"
    make_contact_dataset(path, n=6)
    with open_dataset(path) as ds:
        full = ContactEstimator(ContactConfig(), ds.finger).features(ds)
        keep = [0, 2, 3, 4, 5]
        cfg = ContactConfig(features=ContactConfig().features.__class__(mics=tuple(keep)))
        direct = ContactEstimator(cfg, ds.finger).features(ds)
    np.testing.assert_allclose(mic_columns(full, list(range(6)), keep), direct, rtol=1e-6, atol=1e-6)
    assert direct.shape[1] == 5 * full.shape[1] // 6


def test_config_loads_and_validates():
    from poe.experiments import load_experiment

    cfg = load_experiment("configs/contact_table.yaml", ["contact_table.n_bootstrap=5"])
    assert cfg.contact_table.n_bootstrap == 5 and [r.label for r in cfg.contact_table.rows] == [
        "SVM (baseline)", "MLP (poe)", "SVM, 12-bin bands", "MLP, 12-bin bands", "SVM + servo residual",
        "MLP + servo residual",
        "SVM + residual, 12-bin bands", "MLP + residual, 12-bin bands"]
    assert cfg.contact_table.rows[5].overrides == ["method=mlp", "servo=residual"] and cfg.contact_table.contrast
    with pytest.raises(ValueError, match="not row labels"):
        ContactTableSection(ablation=["KNN"])


@pytest.mark.slow  # about 40 s on the shared 2-core machine (ten small trainings)
def test_small_table_end_to_end(tmp_path):
    from poe.contact.backends import sklearn_available
    from poe.experiments import load_experiment, run

    path = tmp_path / "contact.h5"
    make_contact_dataset(path, n=160)
    cfg = load_experiment("configs/contact_table.yaml",
                          [f"data.path={path}", f"out_dir={tmp_path}", "name=ct", "contact_table.n_bootstrap=40",
                           "contact_table.ablation=[MLP (poe)]",
                           "contact_table.train_overrides=[train.epochs=8, train.lr=3e-3]"])
    results, out = run(cfg, progress=False)
    mlp = results["rows"]["MLP (poe)"]
    assert 0.0 <= mlp["auroc"] <= 1.0 and mlp["ci"]["auroc"][0] <= mlp["auroc"] <= mlp["ci"]["auroc"][1]
    assert mlp["force_mae_n"] is None and results["has_force"] is False
    assert sorted(results["ablation"]["MLP (poe)"]) == [f"mic{i}" for i in range(1, 7)]
    svm = results["rows"]["SVM (baseline)"]
    assert ("skipped" in svm) == (not sklearn_available())
    table = (out / "table.md").read_text()
    assert "| MLP (poe) |" in table and "without" in table and "Euclidean" in table
    assert json.loads((out / "results.json").read_text())["n_test"] == results["n_test"]
    assert (out / "localisation_error.png").stat().st_size > 10_000
    assert (out / "models" / "mlp_poe" / "model.json").is_file()
    assert results["rows"]["MLP + servo residual"]["fit"]["fit_samples"] > 0 and "contact-free floor" in table
    from poe.contact.table import inference_cost

    cost = inference_cost(out / "models" / "mlp_poe", path, frames=5, repeats=1)
    assert cost["method"] == "mlp" and cost["frames"] == 5 and 0 < cost["cpu_ms_min"] < 1000


def test_features_config_is_the_table_plus_new_kinds():
    from poe.experiments import load_experiment

    base = load_experiment("configs/contact_table.yaml").contact_table
    cfg = load_experiment("configs/contact_table_features.yaml").contact_table
    assert [(r.label, r.overrides) for r in cfg.rows[:8]] == [(r.label, r.overrides) for r in base.rows]
    extra = cfg.rows[8:]
    assert len(extra) == 16 and {o for r in extra for o in r.overrides if o.startswith("features.kind=")} == {
        "features.kind=transfer", "features.kind=transfer+coherence", "features.kind=relative",
        "features.kind=power_relative"}
    assert cfg.ablation == base.ablation and len(cfg.paired_pairs) == 8 and len(cfg.contrast_kinds) == 5
