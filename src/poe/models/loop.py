"""The epoch loop of the torch models: seeds, device choice, Adam with early stopping, metrics.

:func:`train_loop` is the loop every torch model (POE-M's key-point MLP, POE-DeepSoRo, the
cloud-supervised POE-M and the contact MLP) trains with; the run level (a
:class:`~poe.models.config.RunConfig` trained on a dataset, the run directory) is
:mod:`poe.models.run`. Budgets are in epochs (``train.epochs``, ``train.patience``);
``train.max_minutes`` is an optional wall-clock cap, off (0) in every shipped config.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import random
import time
from pathlib import Path
from typing import Callable

import numpy as np

from .config import TrainConfig

logger = logging.getLogger(__name__)

__all__ = ["seed_everything", "resolve_device", "MetricsLog", "train_loop"]


def seed_everything(seed: int) -> None:
    """Seed Python, numpy's legacy global RNG and torch (CPU and CUDA)."""
    import torch

    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def resolve_device(name: str = "auto"):
    """``"auto"`` -> CUDA when available, else CPU; ``"cuda"`` without a GPU is a ValueError."""
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("train.device: 'cuda' requested but torch.cuda.is_available() is False")
    if name not in ("cpu", "cuda"):
        raise ValueError(f"train.device: expected 'auto', 'cpu' or 'cuda', got {name!r}")
    return torch.device(name)


class MetricsLog:
    """Append one JSON object per line to ``path`` (or only keep them in memory if None)."""

    def __init__(self, path=None):
        self.path = None if path is None else Path(path)
        self.records: list[dict] = []
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text("")

    def __call__(self, record: dict) -> None:
        rec = {k: (v.item() if hasattr(v, "item") else v) for k, v in record.items()}
        self.records.append(rec)
        if self.path is not None:
            with self.path.open("a") as f:
                f.write(json.dumps(rec) + "\n")


def train_loop(module, n_train: int, batch_loss: Callable, val_loss: Callable, cfg: TrainConfig, *,
               metrics: Callable | None = None, desc: str = "train", keep_start: bool = False) -> dict:
    """Adam with minibatches, early stopping on the validation loss, best state restored.

    Parameters
    ----------
    module : torch.nn.Module
        Already on its device.
    n_train : int
        Training samples; each epoch visits them in a seeded random order.
    batch_loss : callable(idx: LongTensor (b,)) -> scalar tensor
        Loss of a minibatch of training positions ``0..n_train-1``.
    val_loss : callable() -> float
        Validation loss (computed under ``torch.no_grad`` by the caller); NaN means "no
        validation data" (no early stopping, the final state is kept).
    cfg : TrainConfig
    metrics : callable(dict), optional
        Receives ``{"epoch", "train_loss", "val_loss", "best_val_loss", "time_s"}`` per epoch.
    keep_start : bool
        Count the module's starting state as epoch 0 (fine-tuning from loaded weights): its
        validation loss is the first best, and when no epoch beats it the starting state is
        restored (``best_epoch`` 0).

    Returns
    -------
    dict with ``epochs``, ``best_epoch``, ``best_val_loss``, ``final_train_loss``, ``stopped``
    (``"early"``, ``"budget"`` or ``"epochs"``) and ``train_seconds``.
    """
    import torch
    from tqdm.auto import tqdm

    if n_train < 1:
        raise ValueError(f"n_train: expected at least 1 training sample, got {n_train}")
    opt = torch.optim.Adam(module.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    gen = torch.Generator().manual_seed(cfg.seed)
    best, best_epoch, best_state, stale = math.inf, 0, None, 0
    stopped, train_l, epoch = "epochs", math.nan, 0
    t0 = time.perf_counter()
    if keep_start:
        module.eval()
        val0 = float(val_loss())
        if not math.isnan(val0):
            best, best_state = val0, copy.deepcopy(module.state_dict())
            if metrics is not None:
                metrics({"epoch": 0, "train_loss": math.nan, "val_loss": val0, "best_val_loss": val0, "time_s": 0.0})
    bar = tqdm(range(1, cfg.epochs + 1), desc=desc, disable=not cfg.progress, leave=False, dynamic_ncols=True)
    for epoch in bar:
        module.train()
        perm = torch.randperm(n_train, generator=gen)
        total, count = 0.0, 0
        for s in range(0, n_train, cfg.batch_size):
            idx = perm[s: s + cfg.batch_size]
            loss = batch_loss(idx)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"{desc}: loss became {loss.item()} at epoch {epoch}; lower train.lr")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
            count += len(idx)
        train_l = total / count
        module.eval()
        val_l = float(val_loss())
        if math.isnan(val_l):
            pass  # no validation data: run all epochs and keep the final state
        elif val_l < best:
            best, best_epoch, stale = val_l, epoch, 0
            best_state = copy.deepcopy(module.state_dict())
        else:
            stale += 1
        elapsed = time.perf_counter() - t0
        bar.set_postfix(loss=f"{train_l:.4g}", val=f"{val_l:.4g}", best=f"{best:.4g}")
        if metrics is not None:
            metrics({"epoch": epoch, "train_loss": train_l, "val_loss": val_l, "best_val_loss": best,
                     "time_s": round(elapsed, 3)})
        if stale >= cfg.patience:
            stopped = "early"
            break
        if cfg.max_minutes and elapsed * (epoch + 1) / epoch > 60 * cfg.max_minutes:
            stopped = "budget"  # the next epoch would end past the budget
            break
    bar.close()
    if best_state is not None:
        module.load_state_dict(best_state)
    module.eval()
    logger.info("%s: %d epochs (%s), best val %.5g at epoch %d, %.1f s", desc, epoch, stopped, best, best_epoch,
                time.perf_counter() - t0)
    return {"epochs": epoch, "best_epoch": best_epoch, "best_val_loss": best, "final_train_loss": train_l,
            "stopped": stopped, "train_seconds": time.perf_counter() - t0}
