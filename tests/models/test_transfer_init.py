"""init.from_run: POE-M starts from another run's key-point network (fine-tuning, freezing)."""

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
    cfg.init = InitConfig(from_run=str(src_dir), freeze="hidden")
    with PoeDataset(path) as ds:
        model, _ = train_run(cfg, ds)
    before, after = _weights(src), _weights(model)
    linear = [k for k in before if k.endswith("weight")]
    for k in linear[:-1]:
        assert torch.equal(before[k], after[k]), k
    assert not torch.equal(before[linear[-1]], after[linear[-1]])


def test_init_errors(learnable, source_run):
    with pytest.raises(ValueError, match=r"init.freeze: expected 'none' or 'hidden', got 'all'"):
        InitConfig(freeze="all")
    with pytest.raises(ValueError, match=r"init.from_run: fine-tuning is implemented for model 'poem' only, got 'deepsoro'"):
        RunConfig(model="deepsoro", init=InitConfig(from_run="runs/x"))
    path, _ = learnable
    src_dir, _ = source_run
    cfg = fast_config("poem", epochs=1)
    cfg.features = dataclasses.replace(cfg.features, mics=(1, 2, 3))
    cfg.init = InitConfig(from_run=str(src_dir))
    with PoeDataset(path) as ds, pytest.raises(ValueError, match=r"takes 504 input values, this run 252"):
        train_run(cfg, ds)
