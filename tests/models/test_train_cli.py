import json
from pathlib import Path

import numpy as np
import pytest
import torch

from poe.cli.train import main
from poe.config import load_config
from poe.data import PoeDataset
from poe.eval import unidirectional_chamfer
from poe.models import MODEL_KINDS, POEM, Proprioceptor, RunConfig, load

REPO = Path(__file__).resolve().parents[2]
CONFIGS = ["position_knn", "poe_knn", "deepsoro", "poem", "poem_no_mic1", "poem_no_mic6"]


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    """The sim helper's tiny twin dataset (real simulated data); a synthetic file if it is absent."""
    try:
        from poe.sim.testing import tiny_dataset
    except ImportError:  # pragma: no cover - before poe.sim exists
        from .conftest import make_learnable_dataset

        path = tmp_path_factory.mktemp("twin") / "learnable.h5"
        make_learnable_dataset(path)
        return path
    return tiny_dataset(tmp_path_factory.mktemp("twin"))


@pytest.mark.parametrize("name", CONFIGS)
def test_shipped_configs_load(name):
    cfg = load_config(RunConfig, REPO / "configs" / f"{name}.yaml")
    assert cfg.name == name and cfg.model in MODEL_KINDS
    mics = {"poem_no_mic1": (1, 2, 3, 4, 5), "poem_no_mic6": (0, 1, 2, 3, 4)}.get(name)
    assert cfg.features.mics == mics


def test_config_errors_are_clear(tmp_path, capsys):
    with pytest.raises(ValueError, match="unknown key 'train.lrr'"):
        load_config(RunConfig, REPO / "configs" / "poem.yaml", ["train.lrr=1"])
    with pytest.raises(ValueError, match=r"knn.k: expected an int >= 1, got 0"):
        load_config(RunConfig, REPO / "configs" / "poe_knn.yaml", ["knn.k=0"])
    with pytest.raises(ValueError, match="'model': expected one of"):
        load_config(RunConfig, None, ["model=resnet"])
    assert main(["--config", str(REPO / "configs" / "poem.yaml"), "--data", str(tmp_path / "missing.h5"),
                 "--out", str(tmp_path)]) == 2
    assert "dataset not found" in capsys.readouterr().err


def test_poe_train_end_to_end(twin, tmp_path, caplog):
    out = tmp_path / "runs"
    args = ["--config", str(REPO / "configs" / "poem.yaml"), "--data", str(twin), "--out", str(out),
            "--no-progress", "train.epochs=3", "train.max_minutes=0", "poem.max_iters=5"]
    assert main(args) == 0
    run = out / "poem"
    for f in ("config.yaml", "model.json", "checkpoint.pt", "metrics.jsonl", "summary.json"):
        assert (run / f).is_file(), f
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in lines] == [1, 2, 3] and all(np.isfinite(r["train_loss"]) for r in lines)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["model"] == "poem" and summary["epochs"] == 3 and summary["n_fit"] + summary["n_val"] == 48
    assert summary["val_chamfer"]["n"] == summary["n_val"]
    resolved = load_config(RunConfig, run / "config.yaml")
    assert resolved.train.epochs == 3 and resolved.poem.max_iters == 5
    sd = torch.load(run / "checkpoint.pt", weights_only=True)
    assert "keypoints.net.0.weight" in sd and "background_power" in sd

    model = load(run)
    assert isinstance(model, POEM)
    with PoeDataset(twin) as ds:
        test = ds.split["test"][:3]
        clouds = model.predict_dataset(ds, test)
        assert all(np.isfinite(unidirectional_chamfer(ds.cloud(i), c)) for i, c in zip(test, clouds))
        # one call from raw audio + background gives the same cloud as the dataset path
        prop = Proprioceptor(model, ds.background, sr=ds.sr)
        kp = prop.keypoints(ds.audio(test[0]))
        np.testing.assert_allclose(kp, model.predict_keypoints(model.inputs(ds, test[:1]))[0], rtol=1e-5, atol=1e-4)
        used = model.keypoints_used
        np.testing.assert_allclose(prop.mesh(ds.audio(test[0]))[ds.finger.envelope.keypoint_ids[used]], kp[used], atol=1e-6)
        assert prop(ds.audio(test[0])).shape == (8000, 3) and prop.faces.shape[1] == 3

    # a finished run is reused; --force retrains (checked below); trained longer, POE-M must beat the
    # rest shape clearly (3 epochs do not: 3.46 vs 4.09 mm on this data; 40 epochs: 2.53 mm)
    accurate = tmp_path / "runs40"
    assert main([*args[:4], "--out", str(accurate), "--no-progress", "train.epochs=40", "train.max_minutes=0",
                 "poem.max_iters=5"]) == 0
    trained = load(accurate / "poem")
    with PoeDataset(twin) as ds:
        test = ds.split["test"]
        ucd = np.mean([unidirectional_chamfer(ds.cloud(i), c) for i, c in zip(test, trained.predict_dataset(ds, test))])
        rest = trained.surface_samples.points(trained.rest_vertices)
        ucd_rest = np.mean([unidirectional_chamfer(ds.cloud(i), rest) for i in test])
    assert ucd < 0.8 * ucd_rest, (ucd, ucd_rest)

    # a finished run is reused; --force retrains
    stamp = (run / "checkpoint.pt").stat().st_mtime_ns
    assert main(args) == 0
    assert (run / "checkpoint.pt").stat().st_mtime_ns == stamp
    assert main(args + ["--force"]) == 0
    assert (run / "checkpoint.pt").stat().st_mtime_ns != stamp
    # another override is another config: retrained
    assert main(args[:-1] + ["poem.max_iters=4"]) == 0
    assert load_config(RunConfig, run / "config.yaml").poem.max_iters == 4


def test_knn_run_and_train_split_only(twin, tmp_path):
    assert main(["--config", str(REPO / "configs" / "position_knn.yaml"), "--data", str(twin),
                 "--out", str(tmp_path), "--no-progress"]) == 0
    model = load(tmp_path / "position_knn")
    with PoeDataset(twin) as ds:
        # the test split is never stored as a training sample
        assert np.intersect1d(model.train_indices, ds.split["test"]).size == 0
        assert np.all(np.isin(model.train_indices, ds.split["train"]))
