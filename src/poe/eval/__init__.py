"""Metrics and figures for predicted vs observed point clouds.

- :mod:`poe.eval.chamfer` (numpy/scipy): :func:`unidirectional_chamfer` (the paper's
  d_UCD, observed -> predicted, mm), :func:`bidirectional_chamfer`,
  :func:`max_nearest_distance`, :func:`hausdorff`, :func:`nearest_distances`.
- :mod:`poe.eval.summary`: :func:`evaluate_predictions` (per-sample values),
  :func:`summarize` (mean, max, median, quartiles), :func:`format_summary_table`.
- :mod:`poe.eval.bootstrap`: :func:`paired_bootstrap`, :func:`group_bootstrap` (95 % intervals of
  differences of per-sample statistics), :func:`verdict`, :func:`chain_verdict` (three-way verdicts).
- :mod:`poe.eval.resample`: :func:`resample_cloud` (a cloud as exactly ``n`` points).
- :mod:`poe.eval.figures`: :func:`plot_ucd_boxplot`, :func:`plot_clouds_side_by_side`.
- :mod:`poe.eval.chamfer_torch`: differentiable chunked :func:`chamfer_distance` for
  training; imported (with torch) on first access only.
"""

from __future__ import annotations

import importlib

from . import chamfer
from .chamfer import (
    as_cloud,
    bidirectional_chamfer,
    hausdorff,
    max_nearest_distance,
    nearest_distances,
    unidirectional_chamfer,
)
from .bootstrap import STATISTICS, VERDICTS, chain_verdict, group_bootstrap, paired_bootstrap, verdict
from .resample import resample_cloud
from .summary import METRICS, evaluate_predictions, format_summary_table, summarize, summarize_methods

_LAZY = {
    "chamfer_distance": "chamfer_torch",
    "nearest_neighbor_distances": "chamfer_torch",
    "nearest_neighbor_indices": "chamfer_torch",
    "plot_ucd_boxplot": "figures",
    "plot_clouds_side_by_side": "figures",
}


def __getattr__(name: str):
    if name in _LAZY:
        module = importlib.import_module(f"{__name__}.{_LAZY[name]}")
        return getattr(module, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    *chamfer.__all__,
    "METRICS",
    "evaluate_predictions",
    "summarize",
    "summarize_methods",
    "format_summary_table",
    "STATISTICS",
    "VERDICTS",
    "paired_bootstrap",
    "group_bootstrap",
    "verdict",
    "chain_verdict",
    "resample_cloud",
    *_LAZY,
]
