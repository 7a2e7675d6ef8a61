"""Figures of the evaluation: UCD box plot per method, predicted vs observed clouds.

Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas (no
pyplot state, no display needed); functions take ``ax=None``/``fig=None`` and return
what they drew on.  Save with ``fig.savefig(path)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from .chamfer import as_cloud, nearest_distances

__all__ = ["plot_ucd_boxplot", "plot_clouds_side_by_side", "new_figure"]


def new_figure(figsize=(6.4, 4.8), dpi: int = 100, layout: str | None = "constrained"):
    """A pyplot-free figure with an Agg canvas (constrained layout by default)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def plot_ucd_boxplot(
    values_by_method: Mapping[str, object],
    *,
    ax=None,
    unit: str = "mm",
    ylabel: str | None = None,
    title: str | None = None,
    showfliers: bool = True,
    showmeans: bool = False,
):
    """Box plot of per-sample unidirectional Chamfer distance, one box per method.

    As the paper's figure: boxes at the quartiles, median line, whiskers at 1.5 IQR,
    outliers as diamonds.

    Parameters
    ----------
    values_by_method : mapping of name -> (n,) float
        Per-sample UCD per method (e.g. from :func:`poe.eval.evaluate_predictions`).
    ax : matplotlib Axes, optional
        Drawn on if given, else a new figure is made.

    Returns
    -------
    ax : matplotlib Axes
    """
    if not values_by_method:
        raise ValueError("values_by_method: expected at least one method")
    names, data = [], []
    for name, vals in values_by_method.items():
        v = np.asarray(vals, dtype=np.float64)
        if v.ndim != 1 or v.size == 0 or not np.all(np.isfinite(v)):
            raise ValueError(f"values_by_method[{name!r}]: expected finite values of shape (n,) with n >= 1, got {v.shape}")
        names.append(str(name))
        data.append(v)
    if ax is None:
        ax = new_figure(figsize=(1.2 + 1.1 * len(names), 4.0)).add_subplot()
    ax.boxplot(
        data,
        showfliers=showfliers,
        showmeans=showmeans,
        flierprops={"marker": "D", "markersize": 3},
    )
    ax.set_xticks(np.arange(1, len(names) + 1), names, rotation=30 if len(names) > 4 else 0)
    ax.set_ylabel(ylabel or f"unidirectional Chamfer distance [{unit}]")
    if title:
        ax.set_title(title)
    ax.grid(axis="y", alpha=0.3)
    return ax


def _subsample(points: np.ndarray, max_points: int | None, rng) -> np.ndarray:
    if max_points is None or len(points) <= max_points:
        return points
    return points[rng.choice(len(points), size=max_points, replace=False)]


def _set_equal_limits(axes, clouds: list[np.ndarray]) -> None:
    allp = np.concatenate(clouds, axis=0)
    lo, hi = allp.min(0), allp.max(0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 1e-9)
    for ax in axes:
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))


def _checked_panels(observed, predicted, indices, titles, layout) -> list[int]:
    """The sample indices to draw (validated with the other arguments of plot_clouds_side_by_side)."""
    if layout not in ("overlay", "pair"):
        raise ValueError(f"layout: expected 'overlay' or 'pair', got {layout!r}")
    if len(observed) != len(predicted):
        raise ValueError(f"observed and predicted: expected the same number of samples, got {len(observed)} and {len(predicted)}")
    if indices is None:
        indices = list(range(len(observed) if titles is not None else min(8, len(observed))))
    indices = [int(i) for i in indices]
    if not indices:
        raise ValueError("indices: expected at least one sample to draw")
    for i in indices:
        if not 0 <= i < len(observed):
            raise ValueError(f"indices: expected values in [0, {len(observed) - 1}], got {i}")
    if titles is not None and len(titles) != len(indices):
        raise ValueError(f"titles: expected {len(indices)} titles, got {len(titles)}")
    return indices


def plot_clouds_side_by_side(
    observed: Sequence,
    predicted: Sequence,
    *,
    indices: Sequence[int] | None = None,
    titles: Sequence[str] | None = None,
    layout: str = "overlay",
    fig=None,
    max_points: int | None = 3000,
    view: tuple[float, float] = (20.0, -60.0),
    unit: str = "mm",
    seed: int = 0,
):
    """Predicted vs observed clouds for chosen samples, one column per sample.

    ``layout="overlay"`` draws the predicted cloud in grey and the observed points
    coloured by their distance to the nearest predicted point (colour bar in ``unit``);
    the panel title gives the sample's UCD.  ``layout="pair"`` draws predicted (top)
    and observed (bottom) in separate panels with shared limits.

    Parameters
    ----------
    observed, predicted : sequence of (n_i, 3) float
        All samples; ``indices`` chooses which to draw (default: the first 8, or all
        when ``titles`` are given).
    indices : sequence of int, optional
    titles : sequence of str, optional
        One per drawn sample (default ``"sample i"``).
    fig : matplotlib Figure, optional
    max_points : int or None
        Random subsample per cloud for drawing (distances use all points).

    Returns
    -------
    fig : matplotlib Figure
    """
    indices = _checked_panels(observed, predicted, indices, titles, layout)
    rng = np.random.default_rng(seed)
    cols, rows = len(indices), (1 if layout == "overlay" else 2)
    if fig is None:
        fig = new_figure(figsize=(3.2 * cols + (1.0 if layout == "overlay" else 0.0), 3.4 * rows))
    dists, coloured = [], []
    for col, i in enumerate(indices):
        obs = as_cloud(observed[i], f"observed[{i}]")
        pred = as_cloud(predicted[i], f"predicted[{i}]")
        d = nearest_distances(obs, pred)
        dists.append(d)
        title = titles[col] if titles is not None else f"sample {i}"
        title = f"{title}\nUCD {d.mean():.2f} {unit}"
        keep = rng.permutation(len(obs))[: max_points or len(obs)]
        p_draw = _subsample(pred, max_points, rng)
        if layout == "overlay":
            ax = fig.add_subplot(1, cols, col + 1, projection="3d")
            ax.scatter(*p_draw.T, s=1, c="0.7", alpha=0.4, label="predicted")
            sc = ax.scatter(*obs[keep].T, s=2, c=d[keep], cmap="viridis", label="observed")
            coloured.append(sc)
            ax.set_title(title, fontsize=9)
            ax.view_init(*view)
            _set_equal_limits([ax], [obs, pred])
        else:
            top = fig.add_subplot(2, cols, col + 1, projection="3d")
            bottom = fig.add_subplot(2, cols, cols + col + 1, projection="3d")
            top.scatter(*p_draw.T, s=1, c="tab:blue")
            bottom.scatter(*obs[keep].T, s=1, c="tab:red")
            top.set_title(f"{title}\npredicted", fontsize=9)
            bottom.set_title("observed", fontsize=9)
            for ax in (top, bottom):
                ax.view_init(*view)
            _set_equal_limits([top, bottom], [obs, pred])
    if layout == "overlay":
        vmax = max(float(np.max(np.concatenate(dists))), 1e-9)
        for sc in coloured:  # one colour scale for all panels
            sc.set_clim(0.0, vmax)
        fig.colorbar(coloured[-1], ax=fig.axes, shrink=0.7, label=f"distance to prediction [{unit}]")
    return fig
