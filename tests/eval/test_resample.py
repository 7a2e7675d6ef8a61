import numpy as np
import pytest

from poe.eval import resample_cloud


def test_fewer_points_are_a_distinct_subset():
    P = np.random.default_rng(0).normal(size=(50, 3))
    Q = resample_cloud(P, 20, seed=1)
    assert Q.shape == (20, 3)
    rows = {tuple(r) for r in P}
    assert all(tuple(r) in rows for r in Q) and len({tuple(r) for r in Q}) == 20


def test_more_points_keep_every_point():
    P = np.random.default_rng(0).normal(size=(50, 3))
    Q = resample_cloud(P, 130, seed=1)
    assert Q.shape == (130, 3)
    np.testing.assert_array_equal(Q[:50], P)                     # every point kept, in order
    assert {tuple(r) for r in Q[50:]} <= {tuple(r) for r in P}   # the rest are repeats
    np.testing.assert_array_equal(resample_cloud(P, 50), P)


def test_seeded():
    P = np.random.default_rng(0).normal(size=(50, 3))
    np.testing.assert_array_equal(resample_cloud(P, 20, seed=4), resample_cloud(P, 20, seed=4))
    assert not np.array_equal(resample_cloud(P, 20, seed=4), resample_cloud(P, 20, seed=5))


def test_bad_input():
    with pytest.raises(ValueError, match=r"n: expected an int >= 1"):
        resample_cloud(np.zeros((3, 3)), 0)
    with pytest.raises(ValueError, match=r"points: expected shape \(n, 3\)"):
        resample_cloud(np.zeros((3, 2)), 4)
