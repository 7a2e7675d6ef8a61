"""init.from_run: POE-M / POE-DeepSoRo start from another run's network (fine-tuning, freezing)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from poe.config import config_hash, config_to_dict
from poe.data import PoeDataset
from poe.models import RunConfig
from poe.models.config import InitConfig
from poe.models.run import train_run

from .conftest import fast_config


@pytest.fixture(scope="module")
def source_run(learnable, tmp_path_factory):
    path, _ = learnable
    out = tmp_path_factory.mktemp("transfer") / "src"
    with PoeDataset(path) as ds:
        model, _ = train_run(fast_config("poem", epochs=20), ds, out)
    return out, model


def _weights(model):
    return {k: v.clone() for k, v in model.regressor.net.state_dict().items()}


def test_default_init_leaves_run_hash_and_dict():
    assert "init" not in config_to_dict(RunConfig())
    cfg = RunConfig(init=InitConfig(from_run="runs/x"))
    assert config_to_dict(cfg)["init"]["from_run"] == "runs/x" and config_hash(cfg) != config_hash(RunConfig())


def test_tiny_learning_rate_keeps_the_source_model(learnable, source_run):
    """lr ~ 0 and the source's normalisation: the fine-tuned model predicts what the source did."""
    path, _ = learnable
    src_dir, src = source_run
    cfg = fast_config("poem", epochs=2, lr=1e-12)
    cfg.init = InitConfig(from_run=str(src_dir))
    with PoeDataset(path) as ds:
        model, summary = train_run(cfg, ds)
        x = model.inputs(ds, ds.split["test"][:5])
        np.testing.assert_allclose(model.predict_keypoints(x), src.predict_keypoints(x), atol=1e-4)
        fresh, _ = train_run(fast_config("poem", epochs=2, lr=1e-12), ds)
        assert np.nanmax(np.abs(fresh.predict_keypoints(x) - src.predict_keypoints(x))) > 1e-2   # a fresh network differs
    assert summary["init_from_run"] == str(src_dir)


def test_freeze_hidden_trains_only_the_output_layer(learnable, source_run):
    path, _ = learnable
    src_dir, src = source_run
    cfg = fast_config("poem", epochs=3, lr=1e-2)
    cfg.init = InitConfig(from_run=str(src_dir), freeze="hidden", keep_start=False)   # what trains, not the start
    with PoeDataset(path) as ds:
        model, _ = train_run(cfg, ds)
    before, after = _weights(src), _weights(model)
    linear = [k for k in before if k.endswith("weight")]
    for k in linear[:-1]:
        assert torch.equal(before[k], after[k]), k
    assert not torch.equal(before[linear[-1]], after[linear[-1]])


def test_init_errors(learnable, source_run):
    with pytest.raises(ValueError, match=r"init.freeze: expected 'none', 'hidden', 'encoder' or 'decoder', got 'all'"):
        InitConfig(freeze="all")
    with pytest.raises(ValueError, match=r"init.from_run: fine-tuning is implemented for models 'poem' and "
                                         r"'deepsoro', got 'poe_knn'"):
        RunConfig(model="poe_knn", init=InitConfig(from_run="runs/x"))
    with pytest.raises(ValueError, match=r"init.freeze: 'encoder' is not an option of model 'poem' "
                                         r"\(expected one of \['none', 'hidden'\]\)"):
        RunConfig(model="poem", init=InitConfig(from_run="runs/x", freeze="encoder"))
    path, _ = learnable
    src_dir, _ = source_run
    cfg = fast_config("poem", epochs=1)
    cfg.features = dataclasses.replace(cfg.features, mics=(1, 2, 3))
    cfg.init = InitConfig(from_run=str(src_dir))
    with PoeDataset(path) as ds, pytest.raises(ValueError, match=r"takes 504 input values, this run 252"):
        train_run(cfg, ds)


def test_bad_from_run_path_is_one_line_before_training(learnable, tmp_path, capsys):
    path, _ = learnable
    cfg = fast_config("deepsoro", epochs=1)
    cfg.init = InitConfig(from_run=str(tmp_path / "missing"))
    with PoeDataset(path) as ds, pytest.raises(FileNotFoundError, match=r"init.from_run: .*missing is not a finished "
                                                                         r"run directory \(no model.json and "
                                                                         r"checkpoint.pt there\)"):
        train_run(cfg, ds, tmp_path / "out")
    assert not (tmp_path / "out" / "metrics.jsonl").exists()   # refused before the run directory is written
    from poe.cli.train import main

    rc = main(["--config", "configs/poem.yaml", "--data", str(path), "--out", str(tmp_path / "cli"), "--no-progress",
               f"init.from_run={tmp_path / 'missing'}"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "is not a finished run directory" in err, err


# -- POE-DeepSoRo ------------------------------------------------------------------------------
def _deepsoro(epochs=6, lr=3e-3, **train):
    cfg = fast_config("deepsoro", epochs=epochs, lr=lr, **train)
    cfg.deepsoro = dataclasses.replace(cfg.deepsoro, encoder_hidden=(32,), codeword=16, point_hidden=(16, 16),
                                       fold_hidden=(32,), prototype_points=64, target_points=64)
    return cfg


@pytest.fixture(scope="module")
def deepsoro_source(learnable, tmp_path_factory):
    path, _ = learnable
    out = tmp_path_factory.mktemp("transfer") / "ds_src"
    with PoeDataset(path) as ds:
        model, _ = train_run(_deepsoro(epochs=6), ds, out)
    return out, model


def _net(model):
    return {k: v.clone() for k, v in model.net.state_dict().items()}


def test_deepsoro_fine_tuning_starts_from_the_source(learnable, deepsoro_source):
    """lr ~ 0: the fine-tuned model predicts what the source does; a fresh one (same seed) does not."""
    path, _ = learnable
    src_dir, src = deepsoro_source
    cfg = _deepsoro(epochs=1, lr=1e-12)
    cfg.init = InitConfig(from_run=str(src_dir))
    with PoeDataset(path) as ds:
        idx = ds.split["test"][:4]
        model, summary = train_run(cfg, ds)
        fresh, _ = train_run(_deepsoro(epochs=1, lr=1e-12), ds)
        got, want, new = (np.stack(m.predict_dataset(ds, idx)) for m in (model, src, fresh))
    np.testing.assert_allclose(got, want, atol=1e-4)
    assert np.abs(new - want).max() > 0.1                     # the untrained network differs visibly
    assert summary["init_from_run"] == str(src_dir) and summary["init_freeze"] == "none"


@pytest.mark.parametrize("freeze, frozen", [("encoder", ("encoder.",)), ("decoder", ("point_mlp.", "fold.")),
                                            ("hidden", ("encoder.", "point_mlp.", "fold.0."))])
def test_deepsoro_freezing_keeps_frozen_weights_bit_identical(learnable, deepsoro_source, freeze, frozen):
    path, _ = learnable
    src_dir, src = deepsoro_source
    cfg = _deepsoro(epochs=3, lr=1e-2)
    cfg.init = InitConfig(from_run=str(src_dir), freeze=freeze, keep_start=False)   # what trains, not the start
    with PoeDataset(path) as ds:
        model, _ = train_run(cfg, ds)
    before, after = _net(src), _net(model)
    params = [k for k in before if k != "prototype"]
    for k in params:
        if k.startswith(frozen):
            assert torch.equal(before[k], after[k]), k
        else:
            assert not torch.equal(before[k], after[k]), k   # the rest trained


def test_fine_tuning_early_stops_on_the_new_datas_validation_split(learnable, deepsoro_source, tmp_path):
    """init.select=split: the loop validates on the new file's validation part and keeps the best
    state (patience)."""
    import json

    from poe.data import validation_split

    path, _ = learnable
    src_dir, _ = deepsoro_source
    cfg = _deepsoro(epochs=200, lr=3e-2, patience=2)
    cfg.init = InitConfig(from_run=str(src_dir), select="split")
    with PoeDataset(path) as ds:
        _, summary = train_run(cfg, ds, tmp_path / "ft")
        _, val = validation_split(ds.split["train"], cfg.train.val_fraction, cfg.train.seed)
    lines = [json.loads(x) for x in (tmp_path / "ft" / "metrics.jsonl").read_text().splitlines()]
    vals = [r["val_loss"] for r in lines]
    assert summary["stopped"] == "early" and len(lines) < 200 and summary["n_val"] == len(val)
    # epoch 0 is the loaded weights (init.keep_start): the best may be any row, that one included
    assert lines[0]["epoch"] == 0 and [r["epoch"] for r in lines] == list(range(len(lines)))
    assert summary["best_val_loss"] == min(vals) and summary["best_epoch"] == int(np.argmin(vals))
