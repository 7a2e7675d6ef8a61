import numpy as np
import pytest

from poe.eval import chain_verdict, group_bootstrap, paired_bootstrap, verdict
from poe.eval.bootstrap import STATISTICS, worst_fraction_mean


def test_worst_fraction_mean_by_hand():
    v = np.arange(1.0, 41.0)                       # 40 values: the worst 5 % are the 2 largest
    assert worst_fraction_mean(v) == pytest.approx(39.5)
    assert worst_fraction_mean(np.arange(10.0)) == 9.0        # ceil(0.5) = 1 value: the maximum
    assert worst_fraction_mean(np.arange(1.0, 21.0), 0.25) == pytest.approx(18.0)   # 5 largest of 1..20
    rows = worst_fraction_mean(np.stack([v, v[::-1] * 2]))
    assert rows == pytest.approx([39.5, 79.0])                 # reduces the last axis only


def test_constant_difference_gives_a_point_interval():
    rng = np.random.default_rng(1)
    y = rng.gamma(2.0, size=30)
    for stat in STATISTICS:
        res = paired_bootstrap(y + 2.0, y, stat, n_resamples=500)
        assert res.difference == pytest.approx(2.0)
        assert res.ci95 == pytest.approx((2.0, 2.0))           # every resample: same indices for both
        assert verdict(res.ci95, "greater") == "holds" and verdict(res.ci95, "less") == "does not hold"


def test_two_sample_case_by_hand():
    # differences d = [0, 1]: resample means 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4
    res, diffs = paired_bootstrap([1.0, 3.0], [1.0, 2.0], n_resamples=10_000, seed=0, return_distribution=True)
    assert res.difference == 0.5
    assert set(np.unique(diffs)) == {0.0, 0.5, 1.0}
    assert np.mean(diffs == 0.5) == pytest.approx(0.5, abs=0.02)
    assert np.mean(diffs == 0.0) == pytest.approx(0.25, abs=0.02)
    assert res.ci95 == (0.0, 1.0)
    assert verdict(res.ci95, "greater") == "inconclusive"


def test_paired_matches_a_naive_loop():
    rng = np.random.default_rng(2)
    x, y = rng.gamma(2.0, size=57), rng.gamma(2.2, size=57)
    for stat in ("mean", "worst5_mean", "p95"):
        res, diffs = paired_bootstrap(x, y, stat, n_resamples=2500, seed=7, return_distribution=True)
        loop_rng = np.random.default_rng(7)
        naive = []
        for _ in range(2500):                                   # one resample at a time
            i = loop_rng.integers(0, 57, 57)
            a, b = np.sort(x[i]), np.sort(y[i])
            if stat == "mean":
                naive.append(a.mean() - b.mean())
            elif stat == "worst5_mean":
                naive.append(a[-3:].mean() - b[-3:].mean())     # ceil(0.05 * 57) = 3
            else:
                naive.append(np.percentile(a, 95) - np.percentile(b, 95))
        assert diffs == pytest.approx(np.array(naive), abs=1e-12)
        assert res.ci95 == pytest.approx(tuple(np.percentile(naive, [2.5, 97.5])))


def test_group_bootstrap_resamples_within_each_group():
    # constant groups: any resample within each group gives 5 - 2; mixing the groups would not
    res = group_bootstrap(np.full(3, 5.0), np.full(7, 2.0), n_resamples=300)
    assert res.difference == 3.0 and res.ci95 == (3.0, 3.0)
    rng = np.random.default_rng(3)
    x, y = rng.normal(1.0, size=12), rng.normal(size=40)
    res, diffs = group_bootstrap(x, y, n_resamples=1500, seed=4, return_distribution=True)
    loop_rng = np.random.default_rng(4)
    high = np.r_[np.full(12, 12), np.full(40, 40)]
    naive = []
    for _ in range(1500):
        i = loop_rng.integers(0, high)
        naive.append(x[i[:12]].mean() - y[i[12:]].mean())
    assert diffs == pytest.approx(np.array(naive), abs=1e-12)
    assert res.difference == pytest.approx(x.mean() - y.mean())


def test_seeded_and_reproducible():
    rng = np.random.default_rng(5)
    x, y = rng.random(20), rng.random(20)
    assert paired_bootstrap(x, y, seed=3) == paired_bootstrap(x, y, seed=3)
    assert paired_bootstrap(x, y, seed=3).ci95 != paired_bootstrap(x, y, seed=4).ci95


def test_verdicts():
    assert verdict((-2.0, -0.1), "less") == "holds"
    assert verdict((0.1, 2.0), "less") == "does not hold"
    assert verdict((-0.1, 2.0), "less") == "inconclusive"
    assert verdict((0.1, 2.0), "greater") == "holds"
    assert verdict((-2.0, -0.1), "greater") == "does not hold"
    assert verdict((0.0, 1.0), "greater") == "inconclusive"   # an interval touching 0 does not exclude it
    assert chain_verdict(["holds", "holds"]) == "holds"
    assert chain_verdict(["holds", "inconclusive"]) == "inconclusive"
    assert chain_verdict(["inconclusive", "does not hold"]) == "does not hold"
    with pytest.raises(ValueError, match="expected 'less' or 'greater'"):
        verdict((0.0, 1.0), "lower")
    with pytest.raises(ValueError, match="expected at least one link"):
        chain_verdict([])


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match=r"x and y: expected the same shape \(n,\)"):
        paired_bootstrap(np.ones(3), np.ones(4))
    with pytest.raises(ValueError, match=r"x: expected shape \(n,\) with n >= 1"):
        paired_bootstrap(np.ones((3, 2)), np.ones(3))
    with pytest.raises(ValueError, match="NaN or inf"):
        group_bootstrap([1.0, np.nan], [1.0])
    with pytest.raises(ValueError, match="statistic: expected one of"):
        paired_bootstrap([1.0], [2.0], "max")
    with pytest.raises(ValueError, match="n_resamples: expected an int >= 1"):
        paired_bootstrap([1.0], [2.0], n_resamples=0)
