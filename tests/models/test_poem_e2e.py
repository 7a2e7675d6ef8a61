"""End-to-end and markerless POE-M (poe.models.poem_e2e) and the beyond-the-paper comparisons."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from .conftest import HIDDEN_MARKER, fast_config, make_learnable_dataset


class NoMarkers:
    """A dataset wrapper whose key points cannot be read (any access fails the test)."""

    def __init__(self, ds):
        self._ds = ds

    def __len__(self):
        return len(self._ds)

    def __getattr__(self, name):
        if name in ("keypoints", "keypoint_visible"):
            raise AssertionError(f"markerless training read ds.{name}")
        return getattr(self._ds, name)


@pytest.fixture(scope="module")
def nan_markers(tmp_path_factory):
    """A 40-sample learnable dataset whose key points are all NaN and invisible."""
    path = tmp_path_factory.mktemp("e2e") / "nan_markers.h5"
    make_learnable_dataset(path, n=40, visible=False)
    with h5py.File(path, "r+") as f:
        f["samples/keypoints"][...] = np.nan
    return path


def _config(supervision, **train):
    from poe.models.train import seed_everything

    seed_everything(0)  # the network's initialisation (over seeds 0-5 the losses below fell to 0.59-0.81x)
    train = {"epochs": 12, "patience": 12, "batch_size": 8, **train}
    cfg = fast_config("poem", **train)
    cfg.poem.supervision = supervision
    cfg.poem.layer_iters = 2
    cfg.poem.cloud_points = 400
    cfg.poem.eval_anchors = 3
    cfg.poem.max_iters = 15
    return cfg


def _rest_ucd(ds, idx, n_points):
    """Mean UCD of the rest envelope's outer surface (an untrained POE-M's shape): the oracle."""
    from poe.eval import unidirectional_chamfer
    from poe.models.surface_samples import SurfaceSamples, envelope_outer_face_mask

    env = ds.finger.envelope
    rest = SurfaceSamples(env.vertices, env.faces, n_points, seed=0, face_mask=envelope_outer_face_mask(env))
    pts = rest.points(env.vertices)
    return float(np.mean([unidirectional_chamfer(ds.cloud(int(i)), pts) for i in idx]))


def _ucd(model, ds, idx, n_points):
    from poe.eval import unidirectional_chamfer

    preds = model.predict_dataset(ds, idx, n_points=n_points)
    assert all(p.shape == (n_points, 3) for p in preds)
    return float(np.mean([unidirectional_chamfer(ds.cloud(int(i)), p) for i, p in zip(idx, preds)]))


def test_markerless_learns_from_clouds_without_reading_keypoints(nan_markers, tmp_path):
    from poe.data import PoeDataset, validation_split
    from poe.models import POEM, load

    with PoeDataset(nan_markers) as raw:
        assert np.isnan(raw.keypoints).all() and not raw.keypoint_visible.any()
        ds = NoMarkers(raw)
        model = POEM(_config("markerless", lr=3e-3), raw.finger)
        fit, val = validation_split(raw.split["train"], 0.2)
        info = model.fit(ds, fit, val)
        assert info["supervision"] == "markerless"
        assert model.keypoints_used.all() and info["keypoints_used"] == list(range(raw.finger.n_keypoints))
        assert info["best_val_loss"] < 0.9 * info["val_cloud_initial_mm"]
        # against an independent oracle: the rest shape, scored by poe.eval on the training samples
        trained, rest = _ucd(model, ds, fit, 2000), _rest_ucd(raw, fit, 2000)
        assert trained < 0.9 * rest, (trained, rest)
        assert np.isfinite(model.predict_keypoints(model.inputs(ds, fit[:3]))).all()
        model.save(tmp_path / "ml")
        again = load(tmp_path / "ml")
        a = model.predict_dataset(ds, fit[:3], n_points=500)
        b = again.predict_dataset(ds, fit[:3], n_points=500)
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), atol=1e-9)


def test_e2e_fine_tunes_the_marker_model_and_lowers_the_cloud_loss(learnable, tmp_path):
    from poe.data import PoeDataset, validation_split
    from poe.models import POEM, load

    path, _ = learnable
    with PoeDataset(path) as ds:
        cfg = _config("e2e")
        cfg.poem.mic_dropout = 0.3
        model = POEM(cfg, ds.finger)
        fit, val = validation_split(ds.split["train"], 0.2)
        records = []
        info = model.fit(ds, fit, val, metrics=records.append)
        assert info["supervision"] == "e2e"
        assert {r["phase"] for r in records} == {"markers", "cloud"}
        assert info["marker_phase"]["epochs"] >= 1 and info["val_rmse_mm"] is not None
        assert not model.keypoints_used[HIDDEN_MARKER] and model.keypoints_used.sum() == ds.finger.n_keypoints - 1
        assert info["best_val_loss"] <= info["val_cloud_initial_mm"]
        cloud = [r["val_loss"] for r in records if r["phase"] == "cloud"]
        assert min(cloud) == pytest.approx(info["best_val_loss"])
        model.save(tmp_path / "e2e")
        again = load(tmp_path / "e2e")
        assert again.config.poem.supervision == "e2e"
        np.testing.assert_array_equal(again.keypoints_used, model.keypoints_used)
        a = model.predict_dataset(ds, val[:3], n_points=400)
        b = again.predict_dataset(ds, val[:3], n_points=400)
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), atol=1e-9)


def test_e2e_needs_markers(nan_markers):
    from poe.data import PoeDataset, validation_split
    from poe.models import POEM

    with PoeDataset(nan_markers) as ds:
        fit, val = validation_split(ds.split["train"], 0.2)
        with pytest.raises(ValueError, match="no visible key points"):
            POEM(_config("e2e"), ds.finger).fit(ds, fit, val)


def test_rest_scale_standardizer_follows_the_rest_heights():
    from poe.finger import default_finger
    from poe.models.poem_e2e import REST_SCALE, rest_scale_standardizer

    finger = default_finger()
    norm = rest_scale_standardizer(finger)
    z = np.asarray(finger.keypoint_positions)[:, 2]
    assert norm.std.shape == (3 * finger.n_keypoints,)
    for k in range(finger.n_keypoints):
        assert norm.std[3 * k: 3 * k + 3] == pytest.approx([max(1.0, REST_SCALE * z[k])] * 3)
    assert not norm.mean.any()


def test_beyond_comparisons_and_verdicts():
    from poe.experiments.beyond import _compare

    rng = np.random.default_rng(0)
    ref = 1.0 + rng.random(200)
    better = _compare(0.7 * ref, ref, "at_least_as_good", "worst5_mean", 2000, 0)
    assert better["mean"]["difference"] == pytest.approx(-0.3 * ref.mean())
    assert better["mean"]["ci95"][1] < 0 and better["target"] == {"mean": "holds", "worst5_mean": "holds"}
    worse = _compare(1.5 * ref, ref, "within_15_percent", "worst5_mean", 2000, 0)
    assert worse["relative_mean_difference"] == pytest.approx(0.5)
    assert worse["target"]["mean"] == "does not hold"
    close = _compare(1.05 * ref, ref, "within_15_percent", "worst5_mean", 2000, 0)
    assert close["target"]["mean"] == "holds"
    same = _compare(ref + rng.normal(scale=0.3, size=200), ref, "at_least_as_good", "worst5_mean", 2000, 0)
    assert same["target"]["mean"] == "inconclusive"


@pytest.mark.slow  # trains two models and scores them twice: ~25 s on the shared 2-core machine
def test_run_beyond_scores_rows_like_table1_and_reuses_runs(learnable, tmp_path):
    from poe.config import save_config
    from poe.data import PoeDataset
    from poe.eval import unidirectional_chamfer
    from poe.experiments.beyond import BeyondConfig, BeyondRow, run_beyond
    from poe.models import load

    path, _ = learnable
    for sup in ("markers", "markerless"):
        cfg = _config(sup, epochs=4, patience=4)
        cfg.poem.anchor_iters = 30
        save_config(cfg, tmp_path / f"{sup}.yaml")
    cfg = BeyondConfig(rows=[BeyondRow("ref", str(tmp_path / "markers.yaml")),
                             BeyondRow("ml", str(tmp_path / "markerless.yaml"), target="within_15_percent")],
                       n_points=500, bootstrap_resamples=200)
    with PoeDataset(path) as ds:
        res = run_beyond(ds, cfg, tmp_path / "out")
        test = ds.split["test"]
        assert (tmp_path / "out" / "results.json").is_file() and "| ml |" in (tmp_path / "out" / "table.md").read_text()
        assert [r["label"] for r in res["rows"]] == ["ref", "ml"] and not any(r["reused"] for r in res["rows"])
        model = load(res["rows"][1]["run_dir"])
        assert model.config.poem.supervision == "markerless"
        preds = model.predict_dataset(ds, test, n_points=500)
        oracle = [unidirectional_chamfer(ds.cloud(int(i)), p) for i, p in zip(test, preds)]
        np.testing.assert_allclose(res["per_sample"]["ml"], oracle, rtol=1e-9)
        c = res["comparisons"]["ml"]
        diff = np.mean(res["per_sample"]["ml"]) - np.mean(res["per_sample"]["ref"])
        assert c["mean"]["difference"] == pytest.approx(diff) and c["target"]["mean"] in ("holds", "does not hold",
                                                                                            "inconclusive")
        again = run_beyond(ds, cfg, tmp_path / "out")
        assert all(r["reused"] for r in again["rows"])
        assert again["per_sample"] == res["per_sample"]
