"""Fine-tuning's learning rate and epochs chosen by cross-validation over whole trajectories.

``init.select: cv`` (the default of a run with ``init.from_run``, docs/calibration.md "Transfer").
The default early stopping of a fresh run holds out ``train.val_fraction`` of the training samples
at random: at N = 100 robot samples that is 10 samples, drawn from the same four 25-sample
trajectories as the 90 fitted ones (their neighbours in time). Such a split rewards following the
fitted trajectories, and ten samples are too few to rank epochs: on robot_b it picked epoch 14 of a
fine-tuning whose every epoch was worse than the loaded weights on the held-out trajectories.

Here instead the training samples' trajectories are cut into ``init.cv_folds`` contiguous groups;
each fold starts from the loaded weights, trains on the other folds at each candidate learning rate
``train.lr * s`` (``init.lr_scales``) with the usual early stopping on the held-out fold (patience
``train.patience``), and records the held-out loss per epoch (epoch 0: the loaded weights); a fold
that stopped before another is trained again (same seed, so the same epochs, then more) to the
longest fold's last epoch, so no fold's early stop cuts the others' curves short. The held-out
losses, weighted by the fold sizes, are averaged per (learning rate, epoch). ``init.cv_rule: one_se`` (default) takes, of the candidates within one standard
error of the smallest mean, the one that moves least from the loaded weights (epoch 0 first, with
``init.keep_start``): the minimum of ~100 noisy candidates is biased low, and with four trajectories
one of them can carry the whole gain (robot_b, N = 100). ``min`` takes the smallest mean. One last
training on all the training samples runs that many epochs at that learning rate and keeps its final
state (epoch 0: the loaded weights bit-identically). Every sample is held out once, whole
trajectories at a time, and the test split is never read.
"""

from __future__ import annotations

import copy
import logging
import math

import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["trajectory_folds", "fold_matrix", "choose", "fit_with_cv"]


def trajectory_folds(groups, n_folds: int) -> list[np.ndarray]:
    """Held-out positions of each fold: whole groups (trajectories), contiguous in order of appearance.

    ``groups`` (n,) per-sample trajectory ids. With fewer than
    ``n_folds`` groups there are as many folds as groups; with one group the samples are cut into
    ``n_folds`` contiguous blocks instead. Returns a list of sorted (k_f,) int64 arrays that
    partition ``0..n-1``.
    """
    n_folds = int(n_folds)
    if n_folds < 2:
        raise ValueError(f"init.cv_folds: expected >= 2, got {n_folds}")
    groups = np.asarray(groups)
    n = len(groups)
    if n < 2:
        raise ValueError(f"init.select=cv: expected at least 2 training samples, got {n}")
    order = list(dict.fromkeys(groups.tolist()))
    if len(order) < 2:   # one trajectory: contiguous blocks of samples
        return [b.astype(np.int64) for b in np.array_split(np.arange(n), min(n_folds, n))]
    parts = np.array_split(np.arange(len(order)), min(n_folds, len(order)))
    ids = np.asarray(order, dtype=object)
    return [np.flatnonzero(np.isin(groups, ids[p].tolist())).astype(np.int64) for p in parts]


def fold_matrix(curves: list[list[float]]) -> np.ndarray:
    """(folds, L) float64 per-fold held-out losses up to the epochs every fold reached (L: the
    shortest of ``curves``, one list per fold, index = epoch)."""
    if not curves:
        raise ValueError("curves: expected at least one fold")
    length = min(len(c) for c in curves)
    return np.asarray([c[:length] for c in curves], np.float64)


def choose(folds: dict, weights, keep_start: bool, rule: str = "one_se") -> tuple[float, int, float]:
    """``(lr, epoch, mean held-out loss)`` chosen from ``folds`` {lr: (K, L) per-fold losses}.

    Candidates: every (lr, epoch >= 1), and epoch 0 (the loaded weights, the same for every lr)
    with ``keep_start``. ``rule="min"``: the smallest fold-weighted mean loss. ``rule="one_se"``
    (the one-standard-error rule, Hastie et al., *Elements of Statistical Learning* 7.10): of the
    candidates whose mean loss exceeds the smallest one's by at most one standard error of their
    per-fold difference to it, the one that moves least from the loaded weights (smallest
    ``lr * epoch``, Adam's steps being about ``lr`` each; then fewer epochs). Ties: earlier epoch,
    then smaller lr. ``weights`` (K,) fold sizes.
    """
    w = np.asarray(weights, np.float64)
    w = w / w.sum()
    cands = []   # (lr, epoch, per-fold losses (K,))
    for lr, arr in folds.items():
        arr = np.asarray(arr, np.float64)
        if arr.ndim != 2 or arr.shape[0] != len(w):
            raise ValueError(f"folds[{lr}]: expected ({len(w)}, L) per-fold losses, got shape {arr.shape}")
        cands += [(float(lr), e, arr[:, e]) for e in range(arr.shape[1])
                  if (e > 0 or keep_start) and np.all(np.isfinite(arr[:, e]))]
    if not cands:
        raise ValueError("init.select=cv: no finite held-out loss in any fold (no visible markers held out?)")
    starts = [c for c in cands if c[1] == 0]
    if starts:   # epoch 0 is one candidate, whatever the lr
        cands = [c for c in cands if c[1] > 0] + [min(starts, key=lambda c: c[0])]
    means = [float(w @ c[2]) for c in cands]
    best = min(range(len(cands)), key=lambda k: (means[k], cands[k][1], cands[k][0]))
    if rule == "min":
        return cands[best][0], cands[best][1], means[best]
    if rule != "one_se":
        raise ValueError(f"init.cv_rule: expected 'one_se' or 'min', got {rule!r}")
    k_folds = len(w)

    def se(k):   # standard error of the fold-weighted mean of the per-fold difference to the best
        d = cands[k][2] - cands[best][2]
        return math.sqrt(float(w @ (d - w @ d) ** 2) * k_folds / max(k_folds - 1, 1) / k_folds)

    ok = [k for k in range(len(cands)) if means[k] - means[best] <= se(k)]
    pick = min(ok, key=lambda k: (cands[k][0] * cands[k][1], cands[k][1], cands[k][0]))
    return cands[pick][0], cands[pick][1], means[pick]


def _fold_curve(cfg, ds, train_idx, held: np.ndarray, lr: float, epochs: int | None = None) -> list[float]:
    """Held-out loss per epoch (0 = the loaded weights) of one fold at ``lr``: early stopping on the
    held-out fold (``train.patience``), or exactly ``epochs`` epochs when given."""
    from .loop import seed_everything
    from .registry import model_class

    seed_everything(cfg.train.seed)
    fcfg = copy.deepcopy(cfg)
    fcfg.train.lr, fcfg.init.keep_start, fcfg.train.progress = lr, True, False
    if epochs is not None:
        fcfg.train.epochs = fcfg.train.patience = max(int(epochs), 1)
    rec: list[dict] = []
    fit = np.setdiff1d(np.arange(len(train_idx)), held)
    model_class(cfg.model)(fcfg, ds.finger).fit(ds, train_idx[fit], train_idx[held], metrics=rec.append)
    curve = [math.nan] * (max((r["epoch"] for r in rec), default=-1) + 1)
    for r in rec:
        curve[r["epoch"]] = r["val_loss"]
    return curve


def fit_with_cv(cfg, ds, train_idx, *, metrics=None) -> tuple:
    """Fine-tune ``cfg``'s model (``init.from_run`` set) on ``train_idx`` (n,) of ``ds``: the learning
    rate and epochs chosen by :func:`trajectory_folds` cross-validation, then one training on all of
    ``train_idx``. Returns ``(model, info)``; ``info`` holds the train-loop summary and ``cv``."""
    import time

    from .loop import seed_everything
    from .registry import model_class

    tic = time.perf_counter()
    train_idx = np.sort(np.asarray(train_idx, np.int64))
    traj = getattr(ds, "trajectory", None)   # without trajectories: contiguous blocks of samples
    groups = np.zeros(len(train_idx)) if traj is None else np.asarray(traj)[train_idx]
    folds = trajectory_folds(groups, cfg.init.cv_folds)
    sizes = [len(f) for f in folds]
    lrs = sorted({float(cfg.train.lr) * s for s in cfg.init.lr_scales}, reverse=True)
    folds_loss = {}
    for lr in lrs:
        runs = [_fold_curve(cfg, ds, train_idx, held, lr) for held in folds]
        length = max(len(c) for c in runs)   # every fold through every epoch any fold's early stopping reached
        runs = [c if len(c) == length else _fold_curve(cfg, ds, train_idx, held, lr, epochs=length - 1)
                for c, held in zip(runs, folds)]
        folds_loss[lr] = fold_matrix(runs)
    lr, epoch, loss = choose(folds_loss, sizes, cfg.init.keep_start, cfg.init.cv_rule)
    w = np.asarray(sizes, np.float64) / sum(sizes)
    start_loss = float(w @ folds_loss[lrs[0]][:, 0])
    logger.info("init.select=cv: %d folds (%s samples), lr %.3g, %d epochs (held-out loss %.5g; loaded weights %.5g)",
                len(folds), sizes, lr, epoch, loss, start_loss)
    final = copy.deepcopy(cfg)
    final.train.lr = lr
    final.train.epochs = epoch           # 0: the loaded weights unchanged (no epoch runs)
    seed_everything(cfg.train.seed)
    model = model_class(cfg.model)(final, ds.finger)
    info = model.fit(ds, train_idx, np.zeros(0, np.int64), metrics=metrics)
    model.config.train = copy.deepcopy(cfg.train)   # the run's own config, as requested
    info.update({"best_epoch": epoch, "best_val_loss": loss, "stopped": "cv", "epochs": epoch,
                 "final_train_seconds": info.get("train_seconds"), "train_seconds": time.perf_counter() - tic})
    info["cv"] = {"folds": len(folds), "fold_sizes": sizes, "rule": cfg.init.cv_rule, "lr": lr, "epochs": epoch,
                  "held_out_loss": loss, "start_loss": start_loss,
                  "fold_curves": {f"{k:.6g}": np.round(a, 5).tolist() for k, a in folds_loss.items()}}
    return model, info
