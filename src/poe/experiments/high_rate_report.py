"""The table and the figure of ``task: high_rate`` (:mod:`poe.experiments.high_rate`)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["high_rate_markdown", "plot_error_vs_latency", "mean_age_ms"]


def mean_age_ms(row: dict) -> float:
    """Mean age (ms) of the audio behind a mesh when it is ready: half the window plus the frame's compute (p50)."""
    return 500.0 * row["window_s"] + (row["frame_ms_p50"] or 0.0)


def _ci(v) -> str:
    return f"[{v[0]:.2f}, {v[1]:.2f}]"


def high_rate_markdown(results: dict) -> str:
    """Markdown table: one row per (kind, model, hop, filter)."""
    lines = ["# Shape error at the newest audio sample (moving twin)", "",
             "Mean envelope vertex error (mm) against the shape at the newest audio sample of each window; "
             "95 % intervals over 1 s blocks of the test streams (paired with today's pipeline on the same "
             "stream), ratio to today's pipeline on static test samples.", ""]
    for kind, st in results["static"].items():
        lines.append(f"- today's 0.25 s pipeline ({kind}) on {st['n']} static test samples: "
                     f"{st['mean']:.2f} mm {_ci(st['ci95'])}")
    lines += ["", "| kind | model | hop ms | Kalman | windows | error mm [95 %] | at window centre | "
              "- today (moving) [95 %] | / today (static) [95 %] | frame ms p50 / p95 | mean age ms |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in results["rows"]:
        d, q = r["vs_today_moving"], r["vs_today_static"]
        lines.append(f"| {r['kind']} | {r['model']} | {1000 * r['hop_s']:.1f} | {'yes' if r['kalman'] else 'no'} | "
                     f"{r['n_windows']} | {r['mean']:.2f} {_ci(r['ci95'])} | {r['mean_centre']:.2f} | "
                     f"{d['difference']:+.2f} {_ci(d['ci95'])} | {q['ratio']:.2f} {_ci(q['ratio_ci95'])} | "
                     f"{r['frame_ms_p50'] or 0:.1f} / {r['frame_ms_p95'] or 0:.1f} | {mean_age_ms(r):.0f} |")
    causal = [r for r in results["rows"] if "vs_raw" in r]
    if causal:
        lines += ["", "Causal sequence model (poe.models.causal) minus the same window's per-window POE-M, "
                  "paired over the same blocks (mm, 95 %):", ""]
        for r in causal:
            a, k = r["vs_raw"], r["vs_kalman"]
            lines.append(f"- {r['kind']}, {r['model']}, hop {1000 * r['hop_s']:.1f} ms: vs raw {a['difference']:+.2f} "
                         f"{_ci(a['ci95'])}, vs Kalman {k['difference']:+.2f} {_ci(k['ci95'])}")
    return "\n".join(lines) + "\n"


def plot_error_vs_latency(results: dict, path) -> Path:
    """Error (mm, with 95 % intervals) against the mean age of the audio (ms), per kind and filter."""
    from ..eval.figures import new_figure

    fig = new_figure((7.0, 4.5))
    ax = fig.add_subplot()
    markers = {"power": "o", "power_relative": "s", "transfer": "^"}
    for kind in sorted({r["kind"] for r in results["rows"]}):
        for kal, ls in ((False, "-"), (True, "--")):
            rows = sorted((r for r in results["rows"] if r["kind"] == kind and r["kalman"] == kal
                           and r["model"].startswith("moving")), key=mean_age_ms)
            if rows:
                x = [mean_age_ms(r) for r in rows]
                y = [r["mean"] for r in rows]
                err = [[r["mean"] - r["ci95"][0] for r in rows], [r["ci95"][1] - r["mean"] for r in rows]]
                ax.errorbar(x, y, yerr=err, ls=ls, marker=markers.get(kind, "o"), capsize=3,
                            label=f"{kind}, short windows{' + Kalman' if kal else ''}")
        for r in results["rows"]:
            if r["kind"] == kind and r["model"].startswith("static") and not r["kalman"]:
                ax.errorbar([mean_age_ms(r)], [r["mean"]], yerr=[[r["mean"] - r["ci95"][0]], [r["ci95"][1] - r["mean"]]],
                            marker="*", ms=12, capsize=3, ls="none", label=f"{kind}, today's 0.25 s (moving)")
        st = results["static"].get(kind)
        if st:
            ax.axhline(st["mean"], lw=0.8, color="gray", ls=":")
    ax.set_xlabel("mean age of the audio when the mesh is ready (ms): window / 2 + compute")
    ax.set_ylabel("error at the newest sample (mm)")
    ax.set_title("moving twin: error vs latency (dotted: today's pipeline on static samples)")
    ax.legend(fontsize=7)
    fig.savefig(path)
    return Path(path)
