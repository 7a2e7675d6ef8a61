"""Figures: the drawn statistics match the data, ax=None / ax= both work, files are written."""

from __future__ import annotations

import numpy as np
import pytest

from poe.eval import unidirectional_chamfer
from poe.eval.figures import new_figure, plot_clouds_side_by_side, plot_ucd_boxplot


@pytest.fixture(scope="module")
def results():
    rng = np.random.default_rng(8)
    return {"Position-KNN": rng.gamma(2, 3, 60), "POE-KNN": rng.gamma(2, 2.5, 60), "POE-M": rng.gamma(2, 2, 60)}


def test_boxplot_medians_and_outliers(results, tmp_path):
    results = dict(results)
    results["POE-M"] = np.append(results["POE-M"], 100.0)  # an outlier
    ax = plot_ucd_boxplot(results, title="test")
    assert [t.get_text() for t in ax.get_xticklabels()] == list(results)
    # each box has a horizontal median line at the median of its values
    ys = {float(line.get_ydata()[0]) for line in ax.lines
          if len(line.get_ydata()) == 2 and line.get_ydata()[0] == line.get_ydata()[1]}
    for v in results.values():
        assert any(abs(y - np.median(v)) < 1e-12 for y in ys)
    fliers = [line for line in ax.lines if line.get_marker() == "D" and len(line.get_ydata())]
    assert any(100.0 in line.get_ydata() for line in fliers)
    path = tmp_path / "box.png"
    ax.figure.savefig(path)
    assert path.stat().st_size > 1000


def test_boxplot_on_given_axes(results):
    fig = new_figure()
    ax = fig.add_subplot(1, 2, 2)
    assert plot_ucd_boxplot(results, ax=ax) is ax
    with pytest.raises(ValueError, match=r"values_by_method\['x'\]: expected finite values of shape \(n,\)"):
        plot_ucd_boxplot({"x": []})
    with pytest.raises(ValueError, match="expected at least one method"):
        plot_ucd_boxplot({})


@pytest.mark.parametrize("layout, n_panels", [("overlay", 2), ("pair", 4)])
def test_side_by_side(layout, n_panels, tmp_path):
    rng = np.random.default_rng(9)
    obs = [rng.normal(size=(200, 3)) for _ in range(4)]
    pred = [rng.normal(size=(300, 3)) for _ in range(4)]
    fig = plot_clouds_side_by_side(obs, pred, indices=[3, 1], titles=["a", "b"], layout=layout, max_points=50)
    panels = [ax for ax in fig.axes if ax.name == "3d"]
    assert len(panels) == n_panels
    first = panels[0].get_title()
    assert first.startswith("a") and f"UCD {unidirectional_chamfer(obs[3], pred[3]):.2f} mm" in first
    fig.savefig(tmp_path / f"{layout}.png")
    with pytest.raises(ValueError, match=r"indices: expected values in \[0, 3\], got 4"):
        plot_clouds_side_by_side(obs, pred, indices=[4])
    with pytest.raises(ValueError, match="layout: expected 'overlay' or 'pair'"):
        plot_clouds_side_by_side(obs, pred, layout="grid")
    with pytest.raises(ValueError, match=r"observed\[0\]: expected shape \(n, 3\)"):
        plot_clouds_side_by_side([np.zeros((3, 2))], [np.zeros((3, 3))])
