"""Table I of the paper on a dataset: train (or reuse) every row's model, evaluate on the test split."""

from __future__ import annotations

import json
import logging
import re
import time
from pathlib import Path

import numpy as np

from ..config import config_hash, load_config
from ..data import PoeDataset
from ..eval import evaluate_predictions, summarize
from .claims import check_claims
from .config import Table1Config, TableRow

logger = logging.getLogger(__name__)

__all__ = ["run_table1", "table_markdown", "table_latex", "train_or_reuse"]


def _slug(label: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", label.lower()).strip("_")


def _split_key(ds: PoeDataset) -> str:
    import hashlib

    return hashlib.sha256(np.asarray(ds.split["train"], np.int64).tobytes()).hexdigest()[:16]


def train_or_reuse(row: TableRow, extra_overrides: list[str], ds: PoeDataset, run_dir: Path):
    """The fitted model of ``row``: loaded from ``run_dir`` when a finished run with the same
    resolved config, dataset and training split is there, trained (and saved there) otherwise.

    Returns
    -------
    model, summary (dict), reused (bool)
    """
    from ..models import load
    from ..models.config import RunConfig
    from ..models.train import train_run

    cfg = load_config(RunConfig, row.config, [*row.overrides, *extra_overrides, f"name={run_dir.name}"])
    summary_path, split_path = run_dir / "summary.json", run_dir / "split.json"
    if summary_path.is_file() and split_path.is_file():
        summary = json.loads(summary_path.read_text())
        if (summary.get("config_hash") == config_hash(cfg) and summary.get("dataset") == str(ds.path)
                and json.loads(split_path.read_text()).get("train_sha256") == _split_key(ds)):
            logger.info("%s: reusing finished run %s", row.label, run_dir)
            return load(run_dir), summary, True
        logger.info("%s: run %s is stale (config, dataset or split changed); retraining", row.label, run_dir)
    model, summary = train_run(cfg, ds, run_dir)
    split_path.write_text(json.dumps({"train_sha256": _split_key(ds), "n_train": int(len(ds.split["train"]))}))
    return model, summary, False


def _pick_figure_samples(contact: np.ndarray, n: int, seed: int) -> np.ndarray:
    """Positions in the test split to draw: half with contact (when there is any), half without."""
    rng = np.random.default_rng(seed)
    with_c, without = np.flatnonzero(contact), np.flatnonzero(~contact)
    n_c = min(len(with_c), n // 2)
    picks = list(rng.choice(with_c, n_c, replace=False)) if n_c else []
    picks += list(rng.choice(without, min(len(without), n - n_c), replace=False))
    return np.asarray(sorted(picks), dtype=int)


def run_table1(ds: PoeDataset, cfg: Table1Config, out_dir: Path, *, seed: int = 0,
               split_name: str = "stored") -> dict:
    """Evaluate every row on ``ds.split["test"]``; write results, tables and figures into ``out_dir``.

    ``split_name`` only labels the tables (``"stored"``: the dataset's random 80:20 split).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    test = ds.split["test"]
    observed = ds.clouds(test)
    contact = ds.contact[test]
    per_sample: dict[str, np.ndarray] = {}
    rows_out = []
    predictions = {}
    fig_pos = _pick_figure_samples(contact, cfg.figure_samples, seed)
    for row in cfg.rows:
        run_dir = out_dir / "models" / _slug(row.label)
        model, summary, reused = train_or_reuse(row, cfg.train_overrides, ds, run_dir)
        t0 = time.perf_counter()
        predicted = model.predict_clouds(ds, test)
        predict_s = time.perf_counter() - t0
        values = evaluate_predictions(observed, predicted)
        if not np.all(np.isfinite(values)):
            raise ValueError(f"{row.label}: non-finite Chamfer distances")
        per_sample[row.label] = values
        predictions[row.label] = [predicted[k] for k in fig_pos]
        stats = summarize(values)
        rows_out.append({"label": row.label, "input": row.input, "config": row.config, "run_dir": str(run_dir),
                         "reused": reused, "train_seconds": summary.get("train_seconds"),
                         "predict_ms_per_sample": 1000 * predict_s / len(test),
                         "paper_mean": row.paper_mean, "paper_max": row.paper_max,
                         "contact_mean": float(values[contact].mean()) if contact.any() else None,
                         "no_contact_mean": float(values[~contact].mean()) if (~contact).any() else None,
                         **stats})
        logger.info("%s: mean %.2f mm, max %.2f mm over %d test samples", row.label, stats["mean"], stats["max"],
                    stats["n"])
    claims = check_claims(per_sample, contact)
    results = {"dataset": str(ds.path), "source": ds.source, "split": split_name, "n_test": int(len(test)),
               "n_train": int(len(ds.split["train"])), "n_test_contact": int(contact.sum()), "rows": rows_out,
               "claims": claims, "per_sample": {k: v.tolist() for k, v in per_sample.items()},
               "test_indices": test.tolist()}
    (out_dir / "results.json").write_text(json.dumps(results, indent=1))
    (out_dir / "table.md").write_text(table_markdown(results))
    (out_dir / "table.tex").write_text(table_latex(results))
    _figures(test, observed, per_sample, predictions, fig_pos, contact, out_dir)
    return results


def table_markdown(results: dict) -> str:
    """Table I as Markdown: ours (twin or collected data) next to the paper's real-robot numbers."""
    where = "digital twin" if results["source"] == "sim" else results["source"]
    split = ("split by trajectory" if results.get("split") == "trajectory"
             else "random 80:20 split over samples, as in the paper")
    lines = [
        f"Unidirectional Chamfer distance on the test split ({results['n_test']} samples, "
        f"{results['n_test_contact']} with contact; {where}; {split}), mm. "
        "Paper columns: the real robot (Yoo et al., ICRA 2024, Table I), not comparable sample for sample.",
        "",
        "| method | input | mean | max | median | Q1 | Q3 | paper mean (real) | paper max (real) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    fmt = lambda v: "" if v is None else f"{v:.2f}"  # noqa: E731
    for r in results["rows"]:
        lines.append(f"| {r['label']} | {r['input']} | {r['mean']:.2f} | {r['max']:.2f} | {r['median']:.2f} | "
                     f"{r['q1']:.2f} | {r['q3']:.2f} | {fmt(r['paper_mean'])} | {fmt(r['paper_max'])} |")
    lines += ["", "Claims of the paper, checked on this data:", ""]
    for c in results["claims"]:
        verdict = {True: "holds", False: "does not hold", None: "not measurable"}[c["holds"]]
        lines.append(f"- {c['claim']}: **{verdict}** ({c['evidence']})")
    return "\n".join(lines) + "\n"


def table_latex(results: dict) -> str:
    """Table I as a LaTeX tabular."""
    fmt = lambda v: "--" if v is None else f"{v:.2f}"  # noqa: E731
    lines = [r"\begin{tabular}{llrrrr}", r"\toprule",
             r"Method & Input & Avg. (ours) & Max (ours) & Avg. (paper) & Max (paper) \\", r"\midrule"]
    for r in results["rows"]:
        lines.append(f"{r['label']} & {r['input']} & {r['mean']:.2f} & {r['max']:.2f} & "
                     f"{fmt(r['paper_mean'])} & {fmt(r['paper_max'])} \\\\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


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
