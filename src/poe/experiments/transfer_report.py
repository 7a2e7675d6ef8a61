"""Scores, intervals, targets, table and learning curve of ``task: transfer`` (:mod:`.transfer`).

Every row (stand-in x start x N) reports the test split's mean unidirectional Chamfer distance,
the mean of its worst 5 % and its maximum, with 95 % bootstrap intervals of the mean and of the
worst-5 % mean (:func:`poe.eval.bootstrap.paired_bootstrap` against zeros: the interval of the
statistic itself, resampling test samples). The issue's targets compare two rows on the same
test samples: "A within k x B" holds when the paired-bootstrap interval of ``mean(A) - k mean(B)``
lies below 0, does not hold when above, and is inconclusive when it straddles 0
(:func:`poe.eval.bootstrap.verdict`); the ratio ``mean(A) / mean(B)`` is reported with the
percentile interval over the same kind of resamples (:func:`poe.eval.bootstrap.unit_resamples`).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from ..eval.bootstrap import nan_interval, paired_bootstrap, unit_resamples, verdict, worst_fraction_mean

logger = logging.getLogger(__name__)

__all__ = ["report", "row_stats", "within", "transfer_markdown", "plot_learning_curve"]

#: the issue's targets: (label, start A, N of A (None: zero-shot), factor k) against robot-only at the largest N
TARGETS = (("calibrated twin + 100 robot samples within 1.2x of robot-only", 100, 1.2),
           ("zero-shot from the calibrated twin within 2x of robot-only", None, 2.0))


def row_stats(values, n_resamples: int, seed: int) -> dict:
    """mean, worst-5 % mean (with 95 % intervals), max and count (n_scored) of per-sample errors (n,)."""
    v = np.asarray(values, np.float64)
    zeros = np.zeros_like(v)
    m = paired_bootstrap(v, zeros, "mean", n_resamples=n_resamples, seed=seed)
    w = paired_bootstrap(v, zeros, "worst5_mean", n_resamples=n_resamples, seed=seed)
    return {"mean": float(v.mean()), "mean_ci95": list(m.ci95), "worst5_mean": float(worst_fraction_mean(v)),
            "worst5_ci95": list(w.ci95), "max": float(v.max()), "n_scored": int(len(v))}


def within(a, b, factor: float, n_resamples: int, seed: int) -> dict:
    """Is ``mean(a) <= factor * mean(b)`` (paired samples (n,))? Ratio, its interval, the verdict."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    diff = paired_bootstrap(a, factor * b, "mean", n_resamples=n_resamples, seed=seed)
    ratios = np.array([a[i].mean() / b[i].mean() for i in unit_resamples(np.arange(len(a)), n_resamples, seed=seed)])
    return {"ratio": float(a.mean() / b.mean()), "ratio_ci95": nan_interval(ratios), "factor": factor,
            "difference_ci95": list(diff.ci95), "verdict": verdict(diff.ci95, "less")}


def _rows(cfg, jobs: list[dict], done: list[dict]) -> tuple[list[dict], dict]:
    tr = cfg.transfer
    rows, values = [], {}
    for job, res in zip(jobs, done):
        for standin, v in res["scores"].items():
            mode = "zero-shot" if job["n"] is None else ("robot-only" if job["start"] == "robot-only" else "fine-tuned")
            key = (standin, job["start"], job["n"])
            values[key] = np.asarray(v)
            rows.append({"standin": standin, "start": job["start"], "mode": mode, "n": job["n"],
                         **row_stats(v, tr.bootstrap_resamples, cfg.seed), "run_dir": res["run_dir"],
                         "reused": res["reused"], "train_wall_s": res["train_wall_s"], "wall_s": res["wall_s"],
                         **{k: res["summary"].get(k) for k in ("n_fit", "n_val", "epochs", "best_epoch", "stopped",
                                                               "fine_tune_choice")}})
    return rows, values


def _targets(cfg, values: dict) -> dict:
    tr = cfg.transfer
    n_ref = max(tr.n_values)
    out = {}
    for s in tr.standins:
        ref = values.get((s.name, "robot-only", n_ref))
        per = {"reference": f"robot-only N={n_ref}" + ("" if n_ref == 1000 else " (the issue's reference is N=1000; "
                                                                               "not in this grid)")}
        starts = sorted({k[1] for k in values if k[0] == s.name and k[1] != "robot-only"})
        for label, n, factor in TARGETS:
            for start in starts:
                a = values.get((s.name, start, n))
                if ref is None or a is None:
                    continue
                name = label.replace("calibrated", start) if start != "calibrated" else label
                per[name] = {"start": start, "n": n, **within(a, ref, factor, tr.bootstrap_resamples, cfg.seed)}
        out[s.name] = per
    return out


def _comparisons(cfg, values: dict) -> list[dict]:
    """The calibrated twin against each other start at every N (zero-shot included): paired bootstrap
    of the difference of means on the same test samples; "holds" = the calibrated start is lower."""
    tr, out = cfg.transfer, []
    for (standin, start, n), a in values.items():
        if start != "calibrated":
            continue
        for (s2, other, n2), b in values.items():
            if s2 == standin and n2 == n and other not in ("calibrated", "robot-only"):
                res = paired_bootstrap(a, b, "mean", n_resamples=tr.bootstrap_resamples, seed=cfg.seed)
                out.append({"standin": standin, "n": n, "a": "calibrated", "b": other, "difference": res.difference,
                            "ci95": list(res.ci95), "verdict": verdict(res.ci95, "less")})
    return out


def _floors(cfg, robots: dict, rows: list[dict]) -> dict:
    """Per stand-in, the mean floor (the true shape in the model's representation) on its test split."""
    from ..data import PoeDataset
    from ..models import load
    from .representation import GroundTruthRenderer, row_floors

    out = {}
    for name, r in robots.items():
        run = next((x["run_dir"] for x in rows if x["standin"] == name), None)
        with PoeDataset(r["path"]) as ds:
            if run is None or not ds.has_mesh:
                out[name] = None
                continue
            test = r["test"]
            floors = row_floors(GroundTruthRenderer(ds, seed=cfg.seed), load(run), test, ds.clouds(test),
                                cfg.transfer.n_points, {})
            out[name] = None if floors is None else float(np.mean(floors))
    return out


def _cell(r: dict) -> str:
    return f"{r['mean']:.2f} [{r['mean_ci95'][0]:.2f}, {r['mean_ci95'][1]:.2f}] / {r['worst5_mean']:.1f}"


def transfer_markdown(results: dict) -> str:
    """One table per stand-in (rows: starts; columns: zero-shot and each N) and the targets."""
    lines = ["# Transfer: POE-M on stand-ins for a robot", "",
             "Unidirectional Chamfer distance on each stand-in's test split, mm: mean [95 % bootstrap interval] / "
             "mean of the worst 5 %.", ""]
    ns = results["n_values"]
    for s in results["standins"]:
        rows = [r for r in results["rows"] if r["standin"] == s]
        floor = results["floors"].get(s)
        lines += [f"## {s} ({results['n_test'][s]} test samples; floor "
                  f"{'n/a' if floor is None else f'{floor:.2f} mm'})",
                  "", "| start | zero-shot | " + " | ".join(f"N = {n}" for n in ns) + " |",
                  "|---|---|" + "---|" * len(ns)]
        for start in dict.fromkeys(r["start"] for r in rows):
            by_n = {r["n"]: r for r in rows if r["start"] == start}
            zs = _cell(by_n[None]) if None in by_n else ""
            label = start if start == "robot-only" else f"{start} twin (+ fine-tuning)"
            lines.append(f"| {label} | {zs} | " + " | ".join(_cell(by_n[n]) if n in by_n else "" for n in ns) + " |")
        lines += ["", f"Targets (against {results['targets'][s]['reference']}):", "",
                  "| claim | ratio of means [95 %] | verdict |", "|---|---|---|"]
        for name, t in results["targets"][s].items():
            if name == "reference":
                continue
            ci = t["ratio_ci95"]
            lines.append(f"| {name} | {t['ratio']:.2f} [{ci[0]:.2f}, {ci[1]:.2f}] | {t['verdict']} |")
        comp = [c for c in results.get("comparisons", []) if c["standin"] == s]
        if comp:
            lines += ["", "Calibrated twin against the other twins (difference of means, mm [95 %]; holds: the "
                      "calibrated start is lower):", "", "| N | against | difference | verdict |", "|---|---|---|---|"]
            lines += [f"| {'zero-shot' if c['n'] is None else c['n']} | {c['b']} twin | {c['difference']:+.2f} "
                      f"[{c['ci95'][0]:+.2f}, {c['ci95'][1]:+.2f}] | {c['verdict']} |" for c in comp]
        lines.append("")
    return "\n".join(lines) + "\n"


def plot_learning_curve(results: dict, path: Path) -> None:
    """Error vs N, one line per start (robot-only and each twin + fine-tuning), zero-shot dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    standins = results["standins"]
    fig, axes = plt.subplots(1, len(standins), figsize=(5.5 * len(standins), 4.2), squeeze=False)
    for ax, s in zip(axes[0], standins):
        rows = [r for r in results["rows"] if r["standin"] == s]
        for k, start in enumerate(dict.fromkeys(r["start"] for r in rows)):
            colour = f"C{k}"
            curve = sorted((r for r in rows if r["start"] == start and r["n"] is not None), key=lambda r: r["n"])
            if curve:
                x = [r["n"] for r in curve]
                y = np.array([r["mean"] for r in curve])
                err = np.abs(np.array([r["mean_ci95"] for r in curve]).T - y)
                label = start if start == "robot-only" else f"{start} twin + fine-tuning"
                ax.errorbar(x, y, yerr=err, marker="o", color=colour, capsize=3, label=label)
            for r in rows:
                if r["start"] == start and r["n"] is None:
                    ax.axhline(r["mean"], color=colour, ls="--", lw=1, label=f"{start} twin, zero-shot")
        if results["floors"].get(s) is not None:
            ax.axhline(results["floors"][s], color="0.5", ls=":", lw=1, label="floor")
        ax.set_xscale("log")
        ax.set_xlabel("robot training samples N")
        ax.set_ylabel("mean UCD on the test split (mm)")
        ax.set_title(s)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report(cfg, out: Path, robots: dict, twins: dict, calibrations: dict, jobs: list[dict], done: list[dict],
           timing: dict) -> dict:
    """Write ``results.json``, ``table.md`` and ``learning_curve.png`` into ``out``; returns the results."""
    rows, values = _rows(cfg, jobs, done)
    results = {"standins": [s.name for s in cfg.transfer.standins], "n_values": cfg.transfer.n_values,
               "robots": {k: {"path": str(r["path"]), "n_pool": int(len(r["pool"])), "n_test": int(len(r["test"])),
                              "test_indices": r["test"].tolist()} for k, r in robots.items()},
               "n_test": {k: int(len(r["test"])) for k, r in robots.items()},
               "twins": {k: {"path": str(t["path"]), "label": t["label"], "standins": t["standins"]}
                         for k, t in twins.items()},
               "calibrations": calibrations, "rows": rows, "targets": _targets(cfg, values),
               "comparisons": _comparisons(cfg, values),
               "floors": _floors(cfg, robots, rows) if cfg.transfer.floors else {},
               "bootstrap_resamples": cfg.transfer.bootstrap_resamples, "bootstrap_seed": cfg.seed, "timing": timing,
               "per_sample": [{"standin": k[0], "start": k[1], "n": k[2], "values": v.tolist()}
                              for k, v in values.items()]}
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    (out / "table.md").write_text(transfer_markdown(results))
    plot_learning_curve(results, out / "learning_curve.png")
    return results
