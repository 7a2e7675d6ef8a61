"""Fine-tuning is never worse than its start: the loaded weights are epoch 0 of the early stopping."""

from __future__ import annotations

import math

import pytest
import torch

from poe.data import PoeDataset
from poe.models.config import InitConfig
from poe.models.loop import train_loop
from poe.models.run import train_run

from .conftest import fast_config


def _toy(keep_start: bool, lr: float):
    """y = 2x fitted from the exact answer: every Adam step at a large lr moves away from it."""
    torch.manual_seed(0)
    net = torch.nn.Linear(1, 1)
    with torch.no_grad():
        net.weight.fill_(2.0)
        net.bias.zero_()
    x = torch.linspace(-1, 1, 32)[:, None]
    start = {k: v.clone() for k, v in net.state_dict().items()}

    def batch_loss(idx):
        return ((net(x[idx]) - 2 * x[idx]) ** 2).mean() + 1e-3 * net.bias.sum()   # a pull away from the optimum

    def val_loss():
        with torch.no_grad():
            return float(((net(x) - 2 * x) ** 2).mean())

    seen = []
    cfg = fast_config("poem", epochs=4, patience=10, lr=lr, batch_size=8).train
    info = train_loop(net, 32, batch_loss, val_loss, cfg, keep_start=keep_start, metrics=seen.append)
    return net, start, info, seen


def test_no_better_epoch_keeps_the_start_bit_identically():
    net, start, info, seen = _toy(True, lr=0.5)
    assert info["best_epoch"] == 0 and info["best_val_loss"] == 0.0
    assert all(torch.equal(net.state_dict()[k], v) for k, v in start.items())
    assert seen[0]["epoch"] == 0 and math.isnan(seen[0]["train_loss"]) and len(seen) == 5
    net, start, info, _ = _toy(False, lr=0.5)      # without it, the best trained epoch is kept: not the start
    assert info["best_epoch"] >= 1 and not torch.equal(net.weight, start["weight"])


def test_poem_fine_tune_whose_best_is_epoch_0_returns_the_loaded_weights(learnable, tmp_path):
    path, _ = learnable
    with PoeDataset(path) as ds:
        src, _ = train_run(fast_config("poem", epochs=20), ds, tmp_path / "src")
        cfg = fast_config("poem", epochs=3, lr=5.0)     # each epoch wrecks the network
        cfg.init = InitConfig(from_run=str(tmp_path / "src"))
        model, summary = train_run(cfg, ds)
        cfg.init = InitConfig(from_run=str(tmp_path / "src"), keep_start=False)
        wrecked, _ = train_run(cfg, ds)
    loaded, tuned = src.regressor.net.state_dict(), model.regressor.net.state_dict()
    assert summary["best_epoch"] == 0
    assert all(torch.equal(tuned[k], loaded[k]) for k in loaded)
    assert not all(torch.equal(wrecked.regressor.net.state_dict()[k], loaded[k]) for k in loaded)


@pytest.mark.parametrize("keep", [True, False])
def test_keep_start_is_in_the_run_config(keep):
    from poe.config import config_to_dict
    from poe.models import RunConfig

    cfg = RunConfig(init=InitConfig(from_run="runs/x", keep_start=keep))
    assert config_to_dict(cfg)["init"]["keep_start"] is keep
    assert "init" not in config_to_dict(RunConfig())
