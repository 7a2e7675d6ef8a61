"""The sensitivity map's table and figure (``task: twin_sensitivity``, :mod:`.sensitivity`)."""

from __future__ import annotations

import logging

import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["REPORTED_ROWS", "VERDICT_COLOURS", "marginals", "plot_verdicts", "sensitivity_markdown"]

VERDICT_COLOURS = {"holds": "#4daf4a", "does not hold": "#e41a1c", "inconclusive": "#bdbdbd",
                   "not enough data": "#fdd49e", "not measurable": "#ffffff"}
#: The rows whose mean and tail every grid point reports.
REPORTED_ROWS = ("Position-KNN", "POE-M")


def marginals(results: dict) -> list[dict]:
    """Per claim, factor and level: how many of the points at that level hold / do not hold / are inconclusive."""
    out = []
    for c, claim in enumerate(results["claims"]):
        for i, f in enumerate(results["factors"]):
            for k, level in enumerate(f["levels"]):
                verdicts = [p["claims"][c]["verdict"] for p in results["points"] if p["levels"][i] == k]
                out.append({"claim": c, "factor": f["label"], "level": level,
                            "counts": {v: verdicts.count(v) for v in VERDICT_COLOURS if verdicts.count(v)}})
    return out


def _fmt(row: dict | None, key: str) -> str:
    return "n/a" if row is None or row.get(key) is None else f"{row[key]:.2f}"


def sensitivity_markdown(results: dict) -> str:
    """The sensitivity table: one row per grid point (settings, mean / worst-5 % of the reported
    rows, the verdict of every claim), the claims' legend and the per-level verdict counts."""
    labels = [f["label"] for f in results["factors"]]
    claims = results["claims"]
    head = ["#", *labels, "test (contact)"]
    for r in REPORTED_ROWS:
        head += [f"{r} mean", f"{r} worst 5 %"]
    head += [f"C{c + 1}" for c in range(len(claims))]
    lines = [f"Table I at {len(results['points'])} twin settings ({results['design']} design; base "
             f"`{results['base_sim_config']}` {' '.join(results['base_sim_overrides'])}; rows: "
             f"{', '.join(results['rows'])}). Unidirectional Chamfer distance on each point's test split, mm; "
             "worst 5 % = mean of the worst 5 % of the test samples. Verdicts: 95 % bootstrap intervals "
             "(docs/evaluation.md).", "",
             "| " + " | ".join(head) + " |", "|" + "---:|" * len(head)]
    for p in results["points"]:
        cells = [str(p["index"]), *(f"{p['settings'][l]:g}" for l in labels), f"{p['n_test']} ({p['n_test_contact']})"]
        for r in REPORTED_ROWS:
            cells += [_fmt(p["rows"].get(r), "mean"), _fmt(p["rows"].get(r), "worst5_mean")]
        cells += [c["verdict"] for c in p["claims"]]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Claims:", ""] + [f"- C{c + 1}: {text}" for c, text in enumerate(claims)]
    lines += ["", "Verdicts per factor level (points at that level: holds / does not hold / inconclusive):", "",
              "| claim | " + " | ".join(f"{f['label']} = {v:g}" for f in results["factors"] for v in f["levels"]) + " |",
              "|---|" + "---|" * sum(len(f["levels"]) for f in results["factors"])]
    for c in range(len(claims)):
        cells = [f"C{c + 1}"]
        for m in (m for m in results["marginals"] if m["claim"] == c):
            n = m["counts"]
            cells.append(f"{n.get('holds', 0)} / {n.get('does not hold', 0)} / {n.get('inconclusive', 0)}"
                         + (f" (+{n['not measurable']} n/m)" if n.get("not measurable") else ""))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_verdicts(results: dict, path) -> None:
    """One panel per claim: the grid as a matrix of the first two factors' levels (when each pair
    occurs at most once, as in the L9 array; the other factors' levels are written in the cells),
    else a strip of the points; each cell coloured by the claim's verdict there. Without claims
    (a sweep of rows only, e.g. configs/clip_length.yaml) no figure is written."""
    import textwrap

    if not results.get("claims"):
        logger.info("sensitivity: no claims; no verdict figure")
        return

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    f = results["factors"]
    pts = results["points"]
    pairs = [tuple(p["levels"][:2]) for p in pts]
    matrix = len(f) >= 2 and len(set(pairs)) == len(pairs)
    shape = (len(f[0]["levels"]), len(f[1]["levels"])) if matrix else (1, len(pts))
    n = len(results["claims"])
    fig, axes = plt.subplots(1, n, figsize=(0.9 * shape[1] * n + 1.5, 0.9 * shape[0] + 2.2), squeeze=False)
    for c, ax in enumerate(axes[0]):
        img = np.full((*shape, 3), 0.96)  # cells outside the design: light grey
        for j, p in enumerate(pts):
            r, q = (p["levels"][0], p["levels"][1]) if matrix else (0, j)
            img[r, q] = matplotlib.colors.to_rgb(VERDICT_COLOURS[p["claims"][c]["verdict"]])
            rest = p["levels"][2:] if matrix else p["levels"]
            names = f[2:] if matrix else f
            ax.text(q, r, "\n".join(f"{g['label'][:4]} {g['levels'][k]:g}" for g, k in zip(names, rest)) or f"#{j}",
                    ha="center", va="center", fontsize=6)
        ax.imshow(img, origin="lower", aspect="equal")
        if matrix:
            ax.set_xticks(range(shape[1]), [f"{v:g}" for v in f[1]["levels"]])
            ax.set_yticks(range(shape[0]), [f"{v:g}" for v in f[0]["levels"]])
            ax.set_xlabel(f[1]["label"])
            ax.set_ylabel(f[0]["label"])
        else:
            ax.set_xticks(range(len(pts)), [str(p["index"]) for p in pts])
            ax.set_yticks([])
        ax.set_title(textwrap.fill(f"C{c + 1}: {results['claims'][c].split(' (')[0]}", 30), fontsize=8)
    handles = [Patch(facecolor=col, edgecolor="k", label=v) for v, col in VERDICT_COLOURS.items()]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.suptitle("Claims of Table I over the twin grid (C1..: table.md)", fontsize=9)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95))
    fig.savefig(path, dpi=120)
    plt.close(fig)
