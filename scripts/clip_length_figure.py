"""Figure and table of `poe-eval --config configs/clip_length.yaml` (issue 22).

    python scripts/clip_length_figure.py [runs/clip_length]

Every row's mean and worst-5 % error at every clip length, with 95 % paired bootstrap intervals
(10,000 resamples, seed 0; the points share their shapes and test split) of the change from the
0.25 s clip (the paper's) and, for the new feature kinds, of the difference from the power row of
the same model at the same length; the Welch frames per clip that every feature (and H1) averages.
Writes ``clip_length.png`` and ``clip_length.md`` next to the sweep's results.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from poe.audio import FeatureConfig, FeatureExtractor  # noqa: E402
from poe.eval.bootstrap import paired_bootstrap  # noqa: E402

BASE_S = 0.25


def _points(run: Path) -> dict[float, dict]:
    out = {}
    for d in sorted(run.glob("point_*")):
        point = json.loads((d / "point.json").read_text())
        out[float(point["summary"]["settings"]["clip_s"])] = json.loads((d / "results.json").read_text())
    return dict(sorted(out.items()))


def frames(clip_s: float) -> int:
    """Welch frames of the default features (168 samples, hop 84) in a clip of ``clip_s`` seconds."""
    cfg = FeatureConfig()
    return FeatureExtractor.from_background_power(cfg, np.ones((6, cfg.n_freqs))).n_frames(int(round(clip_s * cfg.sr)))


def _ci(res) -> str:
    return f"{res.difference:+.2f} [{res.ci95[0]:+.2f}, {res.ci95[1]:+.2f}]"


def main(run: Path) -> None:
    pts = _points(run)
    lengths = list(pts)
    base = pts[BASE_S]
    labels = [r["label"] for r in base["rows"]]
    worst = {s: {r["label"]: r["worst5_mean"] for r in res["rows"]} for s, res in pts.items()}
    n_test = len(base["per_sample"][labels[0]])
    lines = [f"{n_test} test samples per point; mean / worst 5 % (mm), then the change of the mean from the "
             f"{BASE_S} s clip with its 95 % paired bootstrap interval.", "",
             "| row | " + " | ".join(f"{s:g} s ({frames(s)} frames)" for s in lengths) + " |",
             "|---|" + "---:|" * len(lengths)]
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for lab in labels:
        x0 = np.asarray(base["per_sample"][lab])
        cells, ys, lo, hi = [], [], [], []
        for s in lengths:
            x = np.asarray(pts[s]["per_sample"][lab])
            cell = f"{x.mean():.2f} / {worst[s][lab]:.2f}"
            if s != BASE_S:
                cell += f" ({_ci(paired_bootstrap(x, x0, 'mean', seed=0))})"
            cells.append(cell)
            own = paired_bootstrap(x, np.zeros_like(x), "mean", seed=0)
            ys.append(x.mean()), lo.append(own.ci95[0]), hi.append(own.ci95[1])
        lines.append(f"| {lab} | " + " | ".join(cells) + " |")
        ys = np.asarray(ys)
        ax.errorbar(lengths, ys, yerr=np.abs(np.stack([lo, hi]) - ys), marker="o", capsize=3, label=lab,
                    ls="--" if lab.startswith("POE-KNN") else "-")
    lines += ["", "New features against power, same model and clip length (mean difference, 95 % paired interval):",
              "", "| row | " + " | ".join(f"{s:g} s" for s in lengths) + " |", "|---|" + "---:|" * len(lengths)]
    for lab in labels:
        model, _, kind = lab.partition(" ")
        ref = f"{model} power"
        if not kind or kind == "power" or ref not in labels:
            continue
        cells = [_ci(paired_bootstrap(np.asarray(pts[s]["per_sample"][lab]), np.asarray(pts[s]["per_sample"][ref]),
                                      "mean", seed=0)) for s in lengths]
        lines.append(f"| {lab} - {ref} | " + " | ".join(cells) + " |")
    if "Position-KNN" in labels:
        lines += ["", "POE-M against the encoders (Position-KNN), same clip length (mean difference, 95 % paired "
                  "interval):", "", "| row | " + " | ".join(f"{s:g} s" for s in lengths) + " |",
                  "|---|" + "---:|" * len(lengths)]
        for lab in (lab for lab in labels if lab.startswith("POE-M")):
            cells = [_ci(paired_bootstrap(np.asarray(pts[s]["per_sample"][lab]),
                                          np.asarray(pts[s]["per_sample"]["Position-KNN"]), "mean", seed=0))
                     for s in lengths]
            lines.append(f"| {lab} - Position-KNN | " + " | ".join(cells) + " |")
    ax.set_xscale("log")
    ax.set_xticks(lengths, [f"{s:g}" for s in lengths])
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("clip length (s)")
    ax.set_ylabel("mean unidirectional Chamfer (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Error vs clip length (bars: 95 % bootstrap interval of the mean)", fontsize=9)
    fig.tight_layout()
    fig.savefig(run / "clip_length.png", dpi=120)
    text = "\n".join(lines).replace("|H1|", "\\|H1\\|") + "\n"
    (run / "clip_length.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "runs/clip_length"))
