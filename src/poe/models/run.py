"""The run level of training: a :class:`~poe.models.config.RunConfig` trained on a dataset.

:func:`train_run` trains any model of a run config on the training split of a dataset and
(optionally) writes a run directory: ``config.yaml``, ``model.json``, the checkpoint,
``metrics.jsonl`` and ``summary.json``. The epoch loop it runs on is :mod:`poe.models.loop`.
"""

from __future__ import annotations

import copy
import json
import logging
import math
import time
from pathlib import Path

import numpy as np

from ..config import config_hash
from .config import RunConfig
from .loop import MetricsLog, resolve_device, seed_everything
from .registry import model_class

logger = logging.getLogger(__name__)

__all__ = ["run_config_hash", "train_run", "validation_chamfer"]


def run_config_hash(config: RunConfig) -> str:
    """:func:`poe.config.config_hash` of a run config without the settings that cannot change the
    trained model (``train.progress``: a progress bar is not a reason to retrain)."""
    cfg = copy.deepcopy(config)
    cfg.train.progress = True
    return config_hash(cfg)


def validation_chamfer(model, ds, indices) -> dict:
    """Unidirectional Chamfer distance from the observed to the predicted cloud (mm), per sample of
    ``indices``, summarised by :func:`poe.eval.summarize` (``mean``, ``max``, quartiles, ``n``).

    The direction is the paper's d_UCD: every observed point's distance to the nearest predicted
    point (a prediction that covers the observed part scores 0, whatever else it holds).
    """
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


def train_run(config: RunConfig, ds, out_dir=None, *, progress: bool | None = None) -> tuple:
    """Train the model of ``config`` on the training split of ``ds``.

    ``progress`` (True / False) overrides ``train.progress`` (the tqdm bars of the epoch loop), as
    ``--no-progress`` of ``poe-train`` and ``poe-eval`` does; None keeps the config's setting. It
    does not change the trained model (nor :func:`run_config_hash`).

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
    if progress is not None:
        cfg.train.progress = bool(progress)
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

    if cfg.init.from_run is not None:  # a bad source path fails before any training
        from .transfer import check_source

        check_source(cfg.init)
    if cfg.model != "position_knn":  # the only model that reads no audio
        from ..audio.health import check_finite_audio

        check_finite_audio(ds, ds.split["train"])
    seed_everything(cfg.train.seed)
    cv = cfg.init.from_run is not None and cfg.init.select == "cv"   # poe.models.finetune_select
    fit_idx, val_idx = validation_split(ds.split["train"], cfg.train.val_fraction, cfg.train.seed)
    if len(fit_idx) == 0 or len(val_idx) == 0:
        raise ValueError(f"{getattr(ds, 'path', 'dataset')}: training split of {len(ds.split['train'])} samples is "
                         f"too small for a validation fraction of {cfg.train.val_fraction}")
    if cv:   # every training sample is held out once by the folds, then fitted
        fit_idx, val_idx = np.sort(np.asarray(ds.split["train"], np.int64)), np.zeros(0, np.int64)
    out = None if out_dir is None else Path(out_dir)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").unlink(missing_ok=True)
    metrics = MetricsLog(None if out is None else out / "metrics.jsonl")
    if cv:
        from .finetune_select import fit_with_cv

        t0 = time.perf_counter()
        model, info = fit_with_cv(cfg, ds, fit_idx, metrics=metrics)
    else:
        model = model_class(cfg.model)(cfg, ds.finger)
        t0 = time.perf_counter()
        info = model.fit(ds, fit_idx, val_idx, metrics=metrics)
    train_seconds = time.perf_counter() - t0
    summary = {"name": cfg.name, "model": cfg.model, "dataset": str(getattr(ds, "path", "")),
               "n_fit": int(len(fit_idx)), "n_val": int(len(val_idx)), "n_test_untouched": int(len(ds.split["test"])),
               "train_seconds": round(train_seconds, 3), "device": str(resolve_device(cfg.train.device)),
               "torch_threads": torch.get_num_threads(), **info}
    if cfg.train.val_chamfer and len(val_idx):
        t1 = time.perf_counter()
        summary["val_chamfer"] = validation_chamfer(model, ds, val_idx)
        # a lookup table (KNN) holds the validation samples: its score is 0 and validates nothing
        summary["val_chamfer_held_out"] = bool(getattr(model, "validation_held_out", True))
        summary["val_predict_seconds"] = round(time.perf_counter() - t1, 3)
    if out is not None:
        model.save(out)
        summary["config_hash"] = requested_hash  # of the config as requested (before sr/channels resolution)
        summary["resolved_config_hash"] = run_config_hash(model.config)
        (out / "summary.json").write_text(json.dumps(_json_safe(summary), indent=1))
        logger.info("wrote run %s", out)
    return model, summary
