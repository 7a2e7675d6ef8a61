"""Per-sample evaluation and summary statistics against independent computations."""

from __future__ import annotations

import statistics

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from poe.eval import METRICS, evaluate_predictions, format_summary_table, summarize, summarize_methods


@pytest.fixture(scope="module")
def dataset():
    rng = np.random.default_rng(5)
    obs = [rng.normal(size=(rng.integers(20, 60), 3)) for _ in range(9)]  # ragged
    pred = [rng.normal(size=(rng.integers(30, 80), 3)) for _ in range(9)]
    return obs, pred


def test_evaluate_predictions_brute_force(dataset):
    obs, pred = dataset
    values = evaluate_predictions(obs, pred)
    expected = [cdist(o, p).min(axis=1).mean() for o, p in zip(obs, pred)]
    np.testing.assert_allclose(values, expected, rtol=1e-12)
    hd = evaluate_predictions(obs, pred, metric="hausdorff")
    np.testing.assert_allclose(hd, [max(cdist(o, p).min(1).max(), cdist(o, p).min(0).max()) for o, p in zip(obs, pred)])
    ucd_max = evaluate_predictions(obs, pred, metric="ucd_max")
    np.testing.assert_allclose(ucd_max, [cdist(o, p).min(1).max() for o, p in zip(obs, pred)])
    custom = evaluate_predictions(obs, pred, metric=lambda o, p: float(len(o)))
    np.testing.assert_array_equal(custom, [len(o) for o in obs])
    assert set(METRICS) >= {"ucd", "ucd_squared", "ucd_max", "chamfer", "chamfer_squared", "hausdorff"}


def test_evaluate_predictions_stacked_arrays():
    rng = np.random.default_rng(0)
    obs, pred = rng.normal(size=(4, 10, 3)), rng.normal(size=(4, 12, 3))
    np.testing.assert_allclose(
        evaluate_predictions(obs, pred), [cdist(o, p).min(1).mean() for o, p in zip(obs, pred)]
    )


def test_evaluate_predictions_errors(dataset):
    obs, pred = dataset
    with pytest.raises(ValueError, match="expected the same number of samples, got 9 and 8"):
        evaluate_predictions(obs, pred[:8])
    with pytest.raises(ValueError, match="expected at least one sample"):
        evaluate_predictions([], [])
    with pytest.raises(ValueError, match="metric: expected one of"):
        evaluate_predictions(obs, pred, metric="l2")
    bad = list(pred)
    bad[3] = np.zeros((0, 3))
    with pytest.raises(ValueError, match=r"predicted\[3\]: expected shape \(n, 3\) with n >= 1"):
        evaluate_predictions(obs, bad)
    with pytest.raises(ValueError, match=r"observed: expected a list of \(n, 3\) clouds"):
        evaluate_predictions(np.zeros((3, 4)), pred[:3])


def test_summarize_against_statistics_module():
    rng = np.random.default_rng(2)
    values = rng.gamma(2.0, 2.0, size=101)
    s = summarize(values)
    q1, med, q3 = statistics.quantiles(values.tolist(), n=4, method="inclusive")
    assert s["median"] == pytest.approx(statistics.median(values.tolist())) == pytest.approx(med)
    assert s["q1"] == pytest.approx(q1) and s["q3"] == pytest.approx(q3)
    assert s["mean"] == pytest.approx(statistics.fmean(values.tolist()))
    assert s["std"] == pytest.approx(statistics.pstdev(values.tolist()))
    assert (s["min"], s["max"], s["n"]) == (min(values), max(values), 101)
    assert summarize([4.0]) == {"mean": 4.0, "std": 0.0, "min": 4.0, "q1": 4.0, "median": 4.0,
                                "q3": 4.0, "max": 4.0, "n": 1}


def test_summarize_errors():
    with pytest.raises(ValueError, match=r"values: expected shape \(n,\) with n >= 1, got \(0,\)"):
        summarize([])
    with pytest.raises(ValueError, match=r"values: expected finite values"):
        summarize([1.0, np.nan])
    with pytest.raises(ValueError, match=r"values: expected shape \(n,\)"):
        summarize(np.zeros((2, 2)))


def test_table():
    res = {"POE-M": [1.0, 2.0, 6.0], "POE-KNN": [3.0, 5.0]}
    assert list(summarize_methods(res)) == ["POE-M", "POE-KNN"]
    table = format_summary_table(res).splitlines()
    assert table[0] == "| method | mean [mm] | max [mm] |"
    assert table[2] == "| POE-M | 3.00 | 6.00 |" and table[3] == "| POE-KNN | 4.00 | 5.00 |"
    with pytest.raises(ValueError, match="columns: unknown statistic 'p90'"):
        format_summary_table(res, columns=("p90",))
