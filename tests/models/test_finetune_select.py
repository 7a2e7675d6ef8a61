"""init.select=cv: fine-tuning's learning rate and epochs by whole-trajectory cross-validation."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
import torch

from poe.data import PoeDataset
from poe.models.config import InitConfig
from poe.models.finetune_select import choose, fold_matrix, trajectory_folds
from poe.models.run import train_run

from .conftest import fast_config


# -- folds ---------------------------------------------------------------------------------------
def test_folds_hold_out_whole_contiguous_trajectories():
    groups = np.repeat([7, 3, 9, 1, 5], 4)          # five trajectories of 4, ids in no order
    folds = trajectory_folds(groups, 2)
    assert [f.tolist() for f in folds] == [list(range(12)), list(range(12, 20))]
    assert np.array_equal(np.sort(np.concatenate(trajectory_folds(groups, 5))), np.arange(20))
    assert [len(f) for f in trajectory_folds(groups, 9)] == [4] * 5            # no more folds than trajectories
    assert [f.tolist() for f in trajectory_folds(np.zeros(5), 2)] == [[0, 1, 2], [3, 4]]   # one trajectory: blocks


def test_fold_errors_are_pinned():
    with pytest.raises(ValueError, match=r"^init.cv_folds: expected >= 2, got 1$"):
        trajectory_folds(np.arange(4), 1)
    with pytest.raises(ValueError, match=r"^init.select=cv: expected at least 2 training samples, got 1$"):
        trajectory_folds(np.arange(1), 2)


# -- the choice against a naive implementation -----------------------------------------------------
def _naive(folds, weights, keep_start, rule):
    """Loops over every candidate, the standard error written out term by term."""
    w = [x / sum(weights) for x in weights]
    k = len(w)
    cands = {}
    for lr, arr in folds.items():
        for e in range(len(arr[0])):
            if e == 0 and not keep_start:
                continue
            key = (0.0, 0) if e == 0 else (lr, e)
            if key not in cands or lr < cands[key][0]:
                cands[key] = (lr, e, [row[e] for row in arr])
    mean = {c: sum(wi * v for wi, v in zip(w, cands[c][2])) for c in cands}
    best = min(cands, key=lambda c: (mean[c], cands[c][1], cands[c][0]))
    if rule == "min":
        return cands[best][0], cands[best][1]
    ok = []
    for c in cands:
        d = [a - b for a, b in zip(cands[c][2], cands[best][2])]
        md = sum(wi * x for wi, x in zip(w, d))
        var = sum(wi * (x - md) ** 2 for wi, x in zip(w, d)) * k / (k - 1) / k
        if mean[c] - mean[best] <= math.sqrt(var):
            ok.append(c)
    pick = min(ok, key=lambda c: (cands[c][0] * cands[c][1], cands[c][1], cands[c][0]))
    return cands[pick][0], cands[pick][1]


@pytest.mark.parametrize("seed,keep_start,rule", list(itertools.product(range(6), [True, False], ["min", "one_se"])))
def test_choice_matches_a_naive_implementation(seed, keep_start, rule):
    rng = np.random.default_rng(seed)
    k = int(rng.integers(2, 6))
    start = rng.uniform(5, 30, size=k)
    folds = {}
    for lr in (1e-3, 3e-4, 1e-4):
        walk = start[:, None] + np.cumsum(rng.normal(-0.3, 2.0, size=(k, int(rng.integers(3, 12)))), axis=1)
        folds[lr] = np.concatenate([start[:, None], walk], axis=1)
    weights = rng.integers(5, 30, size=k).tolist()
    lr, epoch, loss = choose(folds, weights, keep_start, rule)
    want = _naive({a: b.tolist() for a, b in folds.items()}, weights, keep_start, rule)
    assert (epoch, lr if epoch else 0.0) == (want[1], want[0] if want[1] else 0.0)
    w = np.asarray(weights) / sum(weights)
    assert loss == pytest.approx(float(w @ folds[lr][:, epoch]))


def test_one_se_rule_keeps_the_start_when_one_fold_carries_the_gain():
    """The robot_b case at N = 100: one of four trajectories improves a lot, the others not."""
    start = np.array([26.8, 33.2, 14.2, 9.8])
    later = start + np.array([0.5, -12.0, 0.4, 0.6])
    folds = {1e-3: np.stack([start, later], axis=1)}
    assert choose(folds, [25] * 4, True, "min")[1] == 1
    assert choose(folds, [25] * 4, True, "one_se")[1] == 0
    consistent = {1e-3: np.stack([start, start - 3.0 + np.array([0.1, -0.1, 0.2, -0.2])], axis=1)}
    assert choose(consistent, [25] * 4, True, "one_se")[1] == 1     # a gain on every fold is taken


def test_standard_error_is_of_the_fold_weighted_mean_difference():
    """Two folds, differences to the best 1.7 +- 2 (sample sd 2 * sqrt(2), standard error 2): the start
    is within one standard error (a population sd, 2 / sqrt(2), would leave it out)."""
    folds = {1e-3: np.array([[10.0, 6.3], [10.0, 10.3]])}
    assert choose(folds, [1, 1], True, "one_se")[1] == 0
    assert choose({1e-3: np.array([[10.0, 6.3], [10.0, 9.3]])}, [1, 1], True, "one_se")[1] == 1


def test_without_keep_start_epoch_0_never_wins():
    folds = {1e-3: np.array([[1.0, 5.0, 4.0], [1.0, 6.0, 7.0]])}
    assert choose(folds, [1, 1], True, "min")[1] == 0
    assert choose(folds, [1, 1], False, "min")[1:] == (1, 5.5)
    assert choose(folds, [1, 1], False, "one_se")[1] == 1


def test_a_start_without_a_finite_loss_is_no_candidate():
    folds = {1e-3: np.array([[np.nan, 5.0, 4.0], [np.nan, 6.0, 7.0]])}
    assert choose(folds, [1, 1], True, "min")[1:] == (1, 5.5)


def test_fold_matrix_cuts_to_the_shortest_fold_and_choose_checks_shapes():
    assert fold_matrix([[1.0, 2.0, 3.0], [4.0, 5.0]]).tolist() == [[1.0, 2.0], [4.0, 5.0]]
    with pytest.raises(ValueError, match=r"^folds\[0.001\]: expected \(3, L\) per-fold losses, got shape \(2, 2\)$"):
        choose({1e-3: np.ones((2, 2))}, [1, 1, 1], True)
    with pytest.raises(ValueError, match=r"^init.select=cv: no finite held-out loss in any fold"):
        choose({1e-3: np.full((2, 2), np.nan)}, [1, 1], True)


# -- config --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs,exc,message", [
    ({"select": "kfold"}, ValueError, r"^init.select: expected 'cv' or 'split', got 'kfold'$"),
    ({"cv_rule": "two_se"}, ValueError, r"^init.cv_rule: expected 'one_se' or 'min', got 'two_se'$"),
    ({"cv_folds": 1}, ValueError, r"^init.cv_folds: expected an int >= 2, got 1$"),
    ({"cv_folds": 2.5}, TypeError, r"^init.cv_folds: expected an int, got float 2.5$"),
    ({"lr_scales": []}, TypeError, r"^init.lr_scales: expected a non-empty list of numbers, got \[\]$"),
    ({"lr_scales": [1.0, "x"]}, TypeError, r"^init.lr_scales: expected a non-empty list of numbers, got \[1.0, 'x'\]$"),
    ({"lr_scales": [1.0, 0.0]}, ValueError,
     r"^init.lr_scales: expected positive finite multiples of train.lr, got \[1.0, 0.0\]$"),
])
def test_config_errors_are_pinned(kwargs, exc, message):
    with pytest.raises(exc, match=message):
        InitConfig(from_run="runs/x", **kwargs)


# -- runs ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def source_dir(learnable, tmp_path_factory):
    path, _ = learnable
    out = tmp_path_factory.mktemp("finetune_select") / "src"
    with PoeDataset(path) as ds:
        train_run(fast_config("poem", epochs=25), ds, out)
    return out


def test_an_optimal_start_is_kept_bit_identically(learnable, source_dir):
    """Every epoch at a huge learning rate wrecks the network: cross-validation keeps epoch 0."""
    path, _ = learnable
    cfg = fast_config("poem", epochs=3, lr=5.0)
    cfg.init = InitConfig(from_run=str(source_dir), lr_scales=[1.0], cv_rule="min")
    with PoeDataset(path) as ds:
        model, summary = train_run(cfg, ds)
    loaded = torch.load(source_dir / "checkpoint.pt", weights_only=False)
    tuned = model.regressor.net.state_dict()
    assert summary["cv"]["epochs"] == 0 and summary["best_epoch"] == 0 and summary["stopped"] == "cv"
    key = next(k for k in loaded if k.endswith("net.0.weight"))
    assert torch.equal(tuned["0.weight"], loaded[key])
    assert summary["best_val_loss"] <= min(min(c[1:]) for c in summary["cv"]["fold_curves"]["5"])


def test_cv_refits_the_chosen_epochs_on_every_training_sample(learnable, tmp_path):
    """A poor start (trained 1 epoch): cross-validation trains on, and the last training runs the
    chosen number of epochs at the chosen lr on all training samples (no validation split left)."""
    path, _ = learnable
    with PoeDataset(path) as ds:
        train_run(fast_config("poem", epochs=1, lr=1e-4), ds, tmp_path / "weak")
        cfg = fast_config("poem", epochs=12, patience=12, lr=3e-3)
        cfg.init = InitConfig(from_run=str(tmp_path / "weak"), lr_scales=[1.0, 0.1])
        model, summary = train_run(cfg, ds, tmp_path / "ft")
        n_train = len(ds.split["train"])
    cv = summary["cv"]
    assert summary["n_fit"] == n_train and summary["n_val"] == 0 and cv["folds"] == 2
    assert sum(cv["fold_sizes"]) == n_train and cv["epochs"] >= 1 and cv["held_out_loss"] < cv["start_loss"]
    assert cv["lr"] in (3e-3, 3e-4)
    epochs = [json.loads(line)["epoch"] for line in (tmp_path / "ft" / "metrics.jsonl").read_text().splitlines()]
    assert epochs == list(range(1, cv["epochs"] + 1))
    assert model.config.train.lr == 3e-3 and model.config.train.epochs == 12   # the run's config, as requested


def test_split_keeps_the_early_stopping_of_a_fresh_run(learnable, source_dir):
    path, _ = learnable
    cfg = fast_config("poem", epochs=3)
    cfg.init = InitConfig(from_run=str(source_dir), select="split")
    with PoeDataset(path) as ds:
        _, summary = train_run(cfg, ds)
    assert "cv" not in summary and summary["n_val"] > 0 and summary["stopped"] != "cv"


def test_every_fold_runs_to_the_longest_folds_last_epoch(learnable, source_dir):
    """Early stopping per fold (patience 3) ends the folds at different epochs; the folds that stopped
    first are trained on to the longest one's end, their first epochs unchanged (same seed)."""
    from poe.models.finetune_select import _fold_curve

    path, _ = learnable
    cfg = fast_config("poem", epochs=40, patience=3, lr=1e-3)
    cfg.init = InitConfig(from_run=str(source_dir), lr_scales=[1.0])
    with PoeDataset(path) as ds:
        train = np.sort(ds.split["train"])
        folds = trajectory_folds(np.asarray(ds.trajectory)[train], 5)
        alone = [_fold_curve(cfg, ds, train, held, 1e-3) for held in folds]
        _, summary = train_run(cfg, ds)
    got = summary["cv"]["fold_curves"]["0.001"]
    assert len({len(c) for c in alone}) > 1                       # the folds did stop at different epochs
    assert all(len(c) == max(len(a) for a in alone) for c in got)
    for c, a in zip(got, alone):
        np.testing.assert_allclose(c[: len(a)], a, rtol=0, atol=6e-6)   # stored to 5 decimals
