"""The contact table as Markdown (main table, microphone bands, ablation, paired differences, contrast)."""

from __future__ import annotations

import numpy as np

from .contrast import contrast_kinds_lines, contrast_lines

__all__ = ["render_table"]


def _cell(m: dict, key: str, fmt: str) -> str:
    v = m.get(key)
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return "—"
    ci = (m.get("ci") or {}).get(key)
    return f"{v:{fmt}}" + (f" [{ci[0]:{fmt}}, {ci[1]:{fmt}}]" if ci else "")


def render_table(results: dict) -> str:
    """Markdown of the main table, the reference line and the microphone ablation."""
    lines = [f"Test split: {results['n_test']} samples, {results['n_test_contacts']} with contact; "
             f"{int(100 * results['confidence'])} % bootstrap intervals, resampling test "
             f"{'trajectories' if results['bootstrap_unit'] == 'trajectory' else 'samples'} "
             f"({results['n_bootstrap']} resamples). Localisation: Euclidean distance on the rest surface (mm), "
             f"true contacts; location target: {results['location_target']}.", "",
             "| estimator | AUROC | F1 | loc. median (mm) | loc. p90 (mm) | depth MAE (mm) | force MAE (N) |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for label, m in results["rows"].items():
        if "skipped" in m:
            lines.append(f"| {label} | skipped: {m['skipped']} | | | | | |")
            continue
        lines.append(f"| {label} | {_cell(m, 'auroc', '.3f')} | {_cell(m, 'f1', '.3f')} | "
                     f"{_cell(m, 'loc_median_mm', '.1f')} | {_cell(m, 'loc_p90_mm', '.1f')} | "
                     f"{_cell(m, 'depth_mae_mm', '.2f')} | {_cell(m, 'force_mae_n', '.2f')} |")
    ref = results["reference"]
    force = "" if ref.get("force_mae_n") is None else f"{ref['force_mae_n']:.2f}"
    lines.append(f"| chance (mean training location, depth and force) | 0.5 | | {ref['loc_median_mm']:.1f} | "
                 f"{ref['loc_p90_mm']:.1f} | {ref['depth_mae_mm']:.2f} | {force} |")
    bands = [(label, m["by_mic_distance"]) for label, m in results["rows"].items() if "by_mic_distance" in m]
    if bands:
        names = list(bands[0][1])
        lines += ["", "By the true contact's distance to the nearest microphone (AUROC: these contacts against "
                  "every contact-free test sample):", "",
                  "| estimator | " + " | ".join(f"{n}: n, AUROC, loc. median" for n in names) + " |",
                  "|---|" + "---:|" * len(names)]
        for label, b in bands:
            cells = [f"{b[n]['n']}, {b[n]['auroc']:.3f}, " + (f"{b[n]['loc_median_mm']:.1f}" if b[n]['n'] else "—")
                     if b[n]["n"] else "0" for n in names]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    if results["ablation"]:
        lines += ["", "Microphone ablation (the microphone's features removed, estimator retrained):", "",
                  "| estimator | without | AUROC | loc. median (mm) | depth MAE (mm) |", "|---|---|---:|---:|---:|"]
        for label, per_mic in results["ablation"].items():
            for mic, m in per_mic.items():
                lines.append(f"| {label} | {mic} | {_cell(m, 'auroc', '.3f')} | {_cell(m, 'loc_median_mm', '.1f')} | "
                             f"{_cell(m, 'depth_mae_mm', '.2f')} |")
    if results.get("paired"):
        ref = results["paired"]["reference"]
        lines += ["", f"Paired differences against {ref} (every row on the same bootstrap resamples):", "",
                  f"| estimator | AUROC minus {ref}'s | loc. median minus {ref}'s (mm) |", "|---|---:|---:|"]
        for label, m in results["paired"]["rows"].items():
            m2 = {"a": m["d_auroc"], "l": m["d_loc_median_mm"],
                  "ci": {"a": m["ci"].get("d_auroc"), "l": m["ci"].get("d_loc_median_mm")}}
            lines.append(f"| {label} | {_cell(m2, 'a', '+.3f')} | {_cell(m2, 'l', '+.1f')} |")
    if results.get("paired_pairs"):
        lines += ["", "Paired differences of chosen rows (row minus reference row, the same bootstrap resamples):", "",
                  "| row | reference | AUROC difference | loc. median difference (mm) |", "|---|---|---:|---:|"]
        for m in results["paired_pairs"]:
            m2 = {"a": m["d_auroc"], "l": m["d_loc_median_mm"],
                  "ci": {"a": m["ci"].get("d_auroc"), "l": m["ci"].get("d_loc_median_mm")}}
            lines.append(f"| {m['row']} | {m['reference']} | {_cell(m2, 'a', '+.3f')} | {_cell(m2, 'l', '+.1f')} |")
    if results.get("contrast"):
        lines += contrast_lines(results["contrast"])
    if results.get("contrast_kinds"):
        lines += contrast_kinds_lines(results["contrast_kinds"])
    return "\n".join(lines) + "\n"
