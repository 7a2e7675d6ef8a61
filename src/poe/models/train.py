"""Training: seeds, device choice, the epoch loop with early stopping, metrics, and runs.

:func:`train_loop` is the generic loop of the torch models; :func:`train_run` trains any
model of a :class:`~poe.models.config.RunConfig` on a dataset and (optionally) writes a run
directory: ``config.yaml``, ``model.json``, the checkpoint, ``metrics.jsonl`` and
``summary.json``.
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

from ..config import config_hash
from .config import RunConfig, TrainConfig

logger = logging.getLogger(__name__)

__all__ = ["run_config_hash", "seed_everything", "resolve_device", "MetricsLog", "train_loop", "train_run", "validation_chamfer"]


def run_config_hash(config: RunConfig) -> str:
    """:func:`poe.config.config_hash` of a run config without the settings that cannot change the
    trained model (``train.progress``: a progress bar is not a reason to retrain)."""
    cfg = copy.deepcopy(config)
    cfg.train.progress = True
    return config_hash(cfg)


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
               metrics: Callable | None = None, desc: str = "train") -> dict:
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


def validation_chamfer(model, ds, indices) -> dict:
    """Unidirectional Chamfer distance (observed -> predicted, mm) over samples ``indices``."""
    from ..eval import summarize, unidirectional_chamfer

    preds = model.predict_dataset(ds, indices)
    values = [unidirectional_chamfer(ds.cloud(int(i)), p) for i, p in zip(indices, preds)]
    return summarize(values)


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if hasattr(obj, "item"):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def train_run(config: RunConfig, ds, out_dir=None) -> tuple:
    """Train the model of ``config`` on the training split of ``ds``.

    The training split ``ds.split["train"]`` is divided by
    :func:`poe.data.validation_split` into fit and validation samples; the test split is never
    read. With ``out_dir`` the run directory is written (config, checkpoint, ``metrics.jsonl``,
    ``summary.json``).

    Returns
    -------
    model : ShapeModel (fitted)
    summary : dict
    """
    import torch

    cfg = copy.deepcopy(config)
    threads = torch.get_num_threads()
    if cfg.train.threads:
        torch.set_num_threads(cfg.train.threads)
    try:
        return _train_run(cfg, ds, out_dir, run_config_hash(config))
    finally:
        torch.set_num_threads(threads)


def _train_run(cfg: RunConfig, ds, out_dir, requested_hash: str) -> tuple:
    import torch

    from ..data import validation_split
    from . import model_class

    seed_everything(cfg.train.seed)
    fit_idx, val_idx = validation_split(ds.split["train"], cfg.train.val_fraction, cfg.train.seed)
    if len(fit_idx) == 0 or len(val_idx) == 0:
        raise ValueError(f"{getattr(ds, 'path', 'dataset')}: training split of {len(ds.split['train'])} samples is "
                         f"too small for a validation fraction of {cfg.train.val_fraction}")
    out = None if out_dir is None else Path(out_dir)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").unlink(missing_ok=True)
    metrics = MetricsLog(None if out is None else out / "metrics.jsonl")
    model = model_class(cfg.model)(cfg, ds.finger)
    t0 = time.perf_counter()
    info = model.fit(ds, fit_idx, val_idx, metrics=metrics)
    train_seconds = time.perf_counter() - t0
    summary = {"name": cfg.name, "model": cfg.model, "dataset": str(getattr(ds, "path", "")),
               "n_fit": int(len(fit_idx)), "n_val": int(len(val_idx)), "n_test_untouched": int(len(ds.split["test"])),
               "train_seconds": round(train_seconds, 3), "device": str(resolve_device(cfg.train.device)),
               "torch_threads": torch.get_num_threads(), **info}
    if cfg.train.val_chamfer:
        t1 = time.perf_counter()
        summary["val_chamfer"] = validation_chamfer(model, ds, val_idx)
        summary["val_predict_seconds"] = round(time.perf_counter() - t1, 3)
    if out is not None:
        model.save(out)
        summary["config_hash"] = requested_hash  # of the config as requested (before sr/channels resolution)
        summary["resolved_config_hash"] = run_config_hash(model.config)
        (out / "summary.json").write_text(json.dumps(_json_safe(summary), indent=1))
        logger.info("wrote run %s", out)
    return model, summary
