"""Table I of the paper on a dataset: train (or reuse) every row's model, evaluate on the test split."""

from __future__ import annotations

import contextlib
import json
import logging
import time
from pathlib import Path

import numpy as np

from ..config import load_config
from ..data import PoeDataset
from ..eval import evaluate_predictions, summarize
from ..eval.bootstrap import worst_fraction_mean
from ..naming import slug as _slug
from ..parallel import process_pool
from .claims import check_claims
from .config import Table1Config, TableRow
from .registry import Task, register
from .representation import GroundTruthRenderer, predict_points, row_floors
from .tables import table_latex, table_markdown

logger = logging.getLogger(__name__)

__all__ = ["run_table1", "table_markdown", "table_latex", "train_or_reuse"]


def _split_key(ds: PoeDataset) -> str:
    import hashlib

    return hashlib.sha256(np.asarray(ds.split["train"], np.int64).tobytes()).hexdigest()[:16]


def train_or_reuse(row: TableRow, extra_overrides: list[str], ds: PoeDataset, run_dir: Path, *,
                   progress: bool = True):
    """The fitted model of ``row``: loaded from ``run_dir`` when a finished run with the same
    resolved config, dataset and training split is there, trained (and saved there) otherwise.
    ``progress=False`` hides the training progress bars (not part of the run's config hash).

    Returns
    -------
    model, summary (dict), reused (bool)
    """
    from ..models import load
    from ..models.train import train_run

    cfg = _row_config(row, extra_overrides, run_dir, progress)
    summary = _finished_run(cfg, ds, run_dir)
    if summary is not None:
        logger.info("%s: reusing finished run %s", row.label, run_dir)
        return load(run_dir), summary, True
    if (run_dir / "summary.json").is_file():
        logger.info("%s: run %s is stale (config, dataset or split changed); retraining", row.label, run_dir)
    model, summary = train_run(cfg, ds, run_dir)
    split_path = run_dir / "split.json"
    split_path.write_text(json.dumps({"train_sha256": _split_key(ds), "n_train": int(len(ds.split["train"])),
                                      "dataset_created": ds.created}))
    return model, summary, False


def _row_config(row: TableRow, extra_overrides: list[str], run_dir: Path, progress: bool):
    """The resolved training config (:class:`poe.models.config.RunConfig`) of ``row``."""
    from ..models.config import RunConfig

    quiet = [] if progress else ["train.progress=false"]
    return load_config(RunConfig, row.config, [*row.overrides, *extra_overrides, *quiet, f"name={run_dir.name}"])


def _finished_run(cfg, ds: PoeDataset, run_dir: Path) -> dict | None:
    """The summary of the finished run in ``run_dir`` when it has ``cfg``'s hash, ``ds`` (the same
    path and the same file: a dataset simulated again at that path has another ``created``) and its
    training split; else None."""
    from ..models.train import run_config_hash

    summary_path, split_path = run_dir / "summary.json", run_dir / "split.json"
    if not (summary_path.is_file() and split_path.is_file()):
        return None
    summary = json.loads(summary_path.read_text())
    split = json.loads(split_path.read_text())
    if (summary.get("config_hash") == run_config_hash(cfg) and summary.get("dataset") == str(ds.path)
            and split.get("train_sha256") == _split_key(ds) and split.get("dataset_created") == ds.created):
        return summary
    return None


def _scored_row(row: TableRow, cfg: Table1Config, ds: PoeDataset, observed, contact, renderer, floor_cache: dict,
                run_dir: Path, fig_pos, progress: bool) -> dict:
    """Train (or reuse) ``row`` and score it on the test split: ``{"values", "floors", "predictions"
    (at ``fig_pos``), "result"}``."""
    test = ds.split["test"]
    model, summary, reused = train_or_reuse(row, cfg.train_overrides, ds, run_dir, progress=progress)
    model = _whole_training_split(model, ds, row.label)
    t0 = time.perf_counter()
    predicted = predict_points(model, ds, test, cfg.n_points)
    predict_s = time.perf_counter() - t0
    values = evaluate_predictions(observed, predicted)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{row.label}: non-finite Chamfer distances")
    floors = row_floors(renderer, model, test, observed, cfg.n_points, floor_cache)
    return {"values": values, "floors": None if floors is None else floors.tolist(),
            "predictions": [predicted[k] for k in fig_pos],
            "result": _row_result(row, run_dir, summary, reused, values, floors, contact, predict_s, len(test))}


def _row_in_worker(row: TableRow, cfg: Table1Config, path: str, split: dict, run_dir: str, seed: int, fig_pos) -> dict:
    """A worker's job: :func:`_scored_row` of ``row`` on the dataset at ``path`` with ``split``."""
    ds = PoeDataset(path)
    try:
        ds.split = split
        test = ds.split["test"]
        renderer = GroundTruthRenderer(ds, seed=seed) if cfg.floors and ds.has_mesh else None
        return _scored_row(row, cfg, ds, ds.clouds(test), ds.contact[test], renderer, {}, Path(run_dir), fig_pos,
                           False)
    finally:
        ds.close()


def _start_workers(pool, cfg: Table1Config, ds: PoeDataset, out_dir: Path, seed: int, fig_pos) -> dict:
    """Submit the rows whose training pins one torch thread to ``pool``; ``{label: future}``."""
    futures = {}
    for row in cfg.rows:
        run_dir = out_dir / "models" / _slug(row.label)
        if _row_config(row, cfg.train_overrides, run_dir, False).train.threads == 1:
            logger.info("%s: trained (or reused) and scored in a worker process", row.label)
            futures[row.label] = pool.submit(_row_in_worker, row, cfg, str(ds.path), ds.split, str(run_dir), seed,
                                             fig_pos)
    return futures


def _pick_figure_samples(contact: np.ndarray, n: int, seed: int) -> np.ndarray:
    """Positions in the test split to draw: half with contact (when there is any), half without."""
    rng = np.random.default_rng(seed)
    with_c, without = np.flatnonzero(contact), np.flatnonzero(~contact)
    n_c = min(len(with_c), n // 2)
    picks = list(rng.choice(with_c, n_c, replace=False)) if n_c else []
    picks += list(rng.choice(without, min(len(without), n - n_c), replace=False))
    return np.asarray(sorted(picks), dtype=int)


def _whole_training_split(model, ds, label: str):
    """KNN rows retrieve from the whole training split (fit and validation parts): a lookup
    table has nothing to validate, so leaving the validation part out only loses neighbours."""
    from ..models.knn import NearestNeighborModel

    train = np.asarray(ds.split["train"], np.int64)
    if isinstance(model, NearestNeighborModel) and not np.array_equal(np.sort(model.train_indices), train):
        logger.info("%s: lookup table = the whole training split (%d samples, the run stored %d)", label,
                    len(train), len(model.train_indices))
        model.fit(ds, train)
    return model


def _row_result(row: TableRow, run_dir: Path, summary: dict, reused: bool, values, floors, contact, predict_s,
                n_test: int) -> dict:
    stats = summarize(values)
    return {"label": row.label, "input": row.input, "config": row.config, "run_dir": str(run_dir),
            "reused": reused, "train_seconds": summary.get("train_seconds"),
            "predict_ms_per_sample": 1000 * predict_s / n_test,
            "paper_mean": row.paper_mean, "paper_max": row.paper_max,
            "worst5_mean": float(worst_fraction_mean(values)),
            "floor_mean": None if floors is None else float(np.mean(floors)),
            "contact_mean": float(values[contact].mean()) if contact.any() else None,
            "no_contact_mean": float(values[~contact].mean()) if (~contact).any() else None,
            **stats}


def run_table1(ds: PoeDataset, cfg: Table1Config, out_dir: Path, *, seed: int = 0,
               split_name: str = "stored", figures: bool = True, progress: bool = True) -> dict:
    """Evaluate every row on ``ds.split["test"]``; write results, tables and figures into ``out_dir``.

    Every row's output is rendered as ``cfg.n_points`` points (:mod:`.representation`) and its
    floor (a perfect prediction in that representation) is scored alongside. ``split_name`` only
    labels the tables (``"stored"``: the dataset's random 80:20 split). With ``cfg.workers > 1``
    the rows whose training pins one torch thread are trained and scored in worker processes
    meanwhile (the same numbers).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    test = ds.split["test"]
    observed = ds.clouds(test)
    contact = ds.contact[test]
    renderer = GroundTruthRenderer(ds, seed=seed) if cfg.floors and ds.has_mesh else None
    per_sample: dict[str, np.ndarray] = {}
    per_floor: dict[str, list | None] = {}
    floor_cache: dict = {}
    rows_out = []
    predictions = {}
    fig_pos = _pick_figure_samples(contact, cfg.figure_samples, seed)
    with contextlib.ExitStack() as stack:
        futures = {}
        if cfg.workers > 1:
            futures = _start_workers(stack.enter_context(process_pool(cfg.workers)), cfg, ds, out_dir, seed, fig_pos)
        done = {row.label: _scored_row(row, cfg, ds, observed, contact, renderer, floor_cache,
                                       out_dir / "models" / _slug(row.label), fig_pos, progress)
                for row in cfg.rows if row.label not in futures}
        done.update({label: f.result() for label, f in futures.items()})
    for row in cfg.rows:
        r = done[row.label]
        per_sample[row.label], per_floor[row.label] = r["values"], r["floors"]
        predictions[row.label] = r["predictions"]
        rows_out.append(r["result"])
        logger.info("%s: mean %.2f mm, max %.2f mm, floor %s over %d test samples", row.label, r["values"].mean(),
                    r["values"].max(), "n/a" if r["floors"] is None else f"{np.mean(r['floors']):.2f} mm", len(test))
    floor_means = [r["floor_mean"] for r in rows_out if r["floor_mean"] is not None]
    spread = float(max(floor_means) - min(floor_means)) if floor_means else None
    if spread is not None and spread > 0.1:
        logger.warning("the rows' floors differ by %.2f mm (> 0.1 mm): the rows are not on equal footing; "
                       "see docs/evaluation.md (table1.n_points)", spread)
    claims = check_claims(per_sample, contact, n_resamples=cfg.bootstrap_resamples, seed=seed, specs=cfg.claims,
                          min_samples=cfg.min_samples)
    results = {"dataset": str(ds.path), "source": ds.source, "split": split_name, "n_test": int(len(test)),
               "n_train": int(len(ds.split["train"])), "n_test_contact": int(contact.sum()),
               "n_points": cfg.n_points, "floor_spread": spread, "bootstrap_resamples": cfg.bootstrap_resamples,
               "bootstrap_seed": seed, "min_samples": cfg.min_samples, "rows": rows_out, "claims": claims,
               "per_sample": {k: v.tolist() for k, v in per_sample.items()}, "per_sample_floor": per_floor,
               "test_indices": test.tolist()}
    (out_dir / "results.json").write_text(json.dumps(results, indent=1))
    (out_dir / "table.md").write_text(table_markdown(results))
    (out_dir / "table.tex").write_text(table_latex(results))
    if figures:
        _figures(test, observed, per_sample, predictions, fig_pos, contact, out_dir)
    return results


def _figures(test, observed, per_sample, predictions, fig_pos, contact, out_dir: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..eval.figures import plot_clouds_side_by_side, plot_ucd_boxplot

    fig, ax = plt.subplots(figsize=(1.3 * len(per_sample) + 2, 4))
    plot_ucd_boxplot(per_sample, ax=ax, title="Per-sample UCD on the test split")
    ax.tick_params(axis="x", labelrotation=20)
    fig.tight_layout()
    fig.savefig(out_dir / "boxplot.png", dpi=120)
    plt.close(fig)
    if not len(fig_pos):
        return
    obs = [observed[k] for k in fig_pos]
    for label, preds in predictions.items():
        titles = [f"test #{int(test[k])}{' (contact)' if contact[k] else ''}" for k in fig_pos]
        fig = plot_clouds_side_by_side(obs, preds, titles=titles)
        fig.suptitle(label)
        fig.savefig(out_dir / f"predictions_{_slug(label)}.png", dpi=100)
        plt.close(fig)


def _run_task(cfg, ds: PoeDataset, out_dir: Path, progress: bool) -> dict:
    return run_table1(ds, cfg.table1, out_dir, seed=cfg.seed, split_name=cfg.split, progress=progress)


TASK = register(Task("table1", {"table1": Table1Config}, _run_task,
                     ("results.json", "table.md", "table.tex", "boxplot.png"),
                     "Table I of the paper: every method trained (or reused) and scored on the test split"))
