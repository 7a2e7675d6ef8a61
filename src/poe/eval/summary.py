"""Per-sample evaluation of a test set and the statistics the paper reports.

The paper's Table reports, per method, the mean and the maximum over the test
samples of the unidirectional Chamfer distance (UCD); its box plot shows median and
quartiles.  :func:`evaluate_predictions` gives the per-sample values,
:func:`summarize` the statistics, :func:`format_summary_table` a Markdown table.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from .chamfer import (
    as_cloud,
    bidirectional_chamfer,
    hausdorff,
    max_nearest_distance,
    unidirectional_chamfer,
)

logger = logging.getLogger(__name__)

__all__ = ["METRICS", "evaluate_predictions", "summarize", "summarize_methods", "format_summary_table"]

#: Metric names accepted by :func:`evaluate_predictions`, as ``f(observed, predicted)``.
METRICS: dict[str, Callable[[np.ndarray, np.ndarray], float]] = {
    "ucd": unidirectional_chamfer,
    "ucd_squared": lambda o, p: unidirectional_chamfer(o, p, squared=True),
    "ucd_max": max_nearest_distance,
    "chamfer": bidirectional_chamfer,
    "chamfer_squared": lambda o, p: bidirectional_chamfer(o, p, squared=True),
    "hausdorff": hausdorff,
}


def evaluate_predictions(
    observed: Sequence, predicted: Sequence, metric: str | Callable = "ucd"
) -> np.ndarray:
    """One metric value per sample.

    Parameters
    ----------
    observed : sequence of (n_i, 3) float
        Observed (partial) clouds, one per sample; clouds may differ in size.
    predicted : sequence of (m_i, 3) float
        Predicted clouds or mesh vertices, same length as ``observed``.
    metric : str or callable
        A name in :data:`METRICS` (default ``"ucd"``, the paper's metric) or
        ``f(observed_i, predicted_i) -> float``.

    Returns
    -------
    values : (n_samples,) float64

    Raises
    ------
    ValueError
        Different numbers of samples, no samples, an unknown metric, or a bad cloud
        (the message names the sample).
    """
    if isinstance(metric, str):
        if metric not in METRICS:
            raise ValueError(f"metric: expected one of {sorted(METRICS)} or a callable, got {metric!r}")
        fn = METRICS[metric]
    elif callable(metric):
        fn = metric
    else:
        raise ValueError(f"metric: expected one of {sorted(METRICS)} or a callable, got {metric!r}")
    obs, pred = _as_list(observed, "observed"), _as_list(predicted, "predicted")
    if len(obs) != len(pred):
        raise ValueError(f"observed and predicted: expected the same number of samples, got {len(obs)} and {len(pred)}")
    if not obs:
        raise ValueError("observed: expected at least one sample, got none")
    values = np.empty(len(obs))
    for i, (o, p) in enumerate(zip(obs, pred)):
        o = as_cloud(o, f"observed[{i}]")
        p = as_cloud(p, f"predicted[{i}]")
        values[i] = float(fn(o, p))
    return values


def _as_list(clouds, name: str) -> list:
    if isinstance(clouds, np.ndarray):
        if clouds.ndim != 3 or clouds.shape[-1] != 3:
            raise ValueError(f"{name}: expected a list of (n, 3) clouds or shape (batch, n, 3), got {clouds.shape}")
        return list(clouds)
    try:
        return list(clouds)
    except TypeError as exc:
        raise ValueError(f"{name}: expected a sequence of (n, 3) clouds, got {type(clouds).__name__}") from exc


def summarize(values) -> dict[str, float]:
    """Statistics over samples: ``mean, std, min, q1, median, q3, max, n``.

    Quartiles use linear interpolation (``numpy.percentile``'s default, the same as
    matplotlib's box plot).

    Parameters
    ----------
    values : (n,) float
        Per-sample values, finite, ``n >= 1``.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1 or v.size == 0:
        raise ValueError(f"values: expected shape (n,) with n >= 1, got {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("values: expected finite values of shape (n,), got NaN or inf")
    q1, median, q3 = np.percentile(v, [25.0, 50.0, 75.0])
    return {
        "mean": float(v.mean()),
        "std": float(v.std()),
        "min": float(v.min()),
        "q1": float(q1),
        "median": float(median),
        "q3": float(q3),
        "max": float(v.max()),
        "n": int(v.size),
    }


def summarize_methods(values_by_method: Mapping[str, object]) -> dict[str, dict[str, float]]:
    """:func:`summarize` for each method, keeping the mapping's order."""
    return {name: summarize(vals) for name, vals in values_by_method.items()}


def format_summary_table(
    values_by_method: Mapping[str, object],
    *,
    columns: Sequence[str] = ("mean", "max"),
    unit: str = "mm",
    digits: int = 2,
) -> str:
    """A Markdown table, one row per method (the paper's table has mean and max UCD).

    Parameters
    ----------
    values_by_method : mapping of name -> (n,) float
        Per-sample values per method.
    columns : sequence of str
        Keys of :func:`summarize` to show.
    """
    summaries = summarize_methods(values_by_method)
    for c in columns:
        if c not in ("mean", "std", "min", "q1", "median", "q3", "max", "n"):
            raise ValueError(f"columns: unknown statistic {c!r}")
    head = "| method | " + " | ".join(c if c == "n" else f"{c} [{unit}]" for c in columns) + " |"
    rule = "|---|" + "---:|" * len(columns)
    rows = []
    for name, s in summaries.items():
        cells = [str(s[c]) if c == "n" else f"{s[c]:.{digits}f}" for c in columns]
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join([head, rule, *rows])
