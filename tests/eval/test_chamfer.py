"""numpy Chamfer metrics against brute force, scipy's directed_hausdorff and identities."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import cdist, directed_hausdorff

from poe.eval import (
    bidirectional_chamfer,
    hausdorff,
    max_nearest_distance,
    nearest_distances,
    unidirectional_chamfer,
)


@pytest.fixture(scope="module")
def clouds():
    rng = np.random.default_rng(11)
    return rng.normal(scale=20.0, size=(300, 3)), rng.normal(scale=20.0, size=(450, 3)) + [5.0, 0.0, 0.0]


def test_against_brute_force(clouds):
    a, b = clouds
    d = cdist(a, b)  # (300, 450)
    np.testing.assert_allclose(nearest_distances(a, b), d.min(axis=1), rtol=1e-12)
    assert unidirectional_chamfer(a, b) == pytest.approx(d.min(axis=1).mean(), rel=1e-12)
    assert unidirectional_chamfer(a, b, squared=True) == pytest.approx((d.min(axis=1) ** 2).mean(), rel=1e-12)
    assert bidirectional_chamfer(a, b) == pytest.approx(d.min(axis=1).mean() + d.min(axis=0).mean(), rel=1e-12)
    assert bidirectional_chamfer(a, b, squared=True) == pytest.approx(
        (d.min(axis=1) ** 2).mean() + (d.min(axis=0) ** 2).mean(), rel=1e-12
    )


def test_hausdorff_matches_scipy(clouds):
    a, b = clouds
    assert max_nearest_distance(a, b) == pytest.approx(directed_hausdorff(a, b)[0], rel=1e-12)
    assert max_nearest_distance(b, a) == pytest.approx(directed_hausdorff(b, a)[0], rel=1e-12)
    assert hausdorff(a, b) == pytest.approx(max(directed_hausdorff(a, b)[0], directed_hausdorff(b, a)[0]), rel=1e-12)


def test_identities(clouds):
    a, b = clouds
    assert unidirectional_chamfer(a, a) == 0.0
    # observed partial cloud lying on the prediction: zero UCD, but not the other way round
    partial = a[:50]
    assert unidirectional_chamfer(partial, a) == 0.0
    assert unidirectional_chamfer(a, partial) > 0.0
    # a single predicted point: UCD is the mean distance to it
    p = np.array([[1.0, -2.0, 3.0]])
    assert unidirectional_chamfer(a, p) == pytest.approx(np.linalg.norm(a - p, axis=1).mean(), rel=1e-12)
    # translating a one-point cloud by t moves it by |t|
    assert unidirectional_chamfer(p + [3.0, 4.0, 0.0], p) == pytest.approx(5.0)
    assert bidirectional_chamfer(a, b) == pytest.approx(bidirectional_chamfer(b, a), rel=1e-12)


def test_accepts_lists_and_float32(clouds):
    a, b = clouds
    assert unidirectional_chamfer(a.tolist(), b.astype(np.float32)) == pytest.approx(
        unidirectional_chamfer(a, b.astype(np.float32).astype(np.float64)), rel=1e-12
    )


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros((0, 3)), r"observed: expected shape \(n, 3\) with n >= 1, got an empty cloud"),
        (np.zeros((5, 2)), r"observed: expected shape \(n, 3\), got \(5, 2\)"),
        (np.zeros(3), r"observed: expected shape \(n, 3\), got \(3,\)"),
        (np.array([[0.0, np.nan, 1.0]]), r"observed: expected finite coordinates of shape \(n, 3\)"),
        ([["a", "b", "c"]], r"observed: expected shape \(n, 3\) float array"),
    ],
)
def test_bad_clouds(bad, match):
    with pytest.raises(ValueError, match=match):
        unidirectional_chamfer(bad, np.zeros((4, 3)))


def test_bad_predicted_named():
    with pytest.raises(ValueError, match=r"predicted: expected shape \(n, 3\)"):
        unidirectional_chamfer(np.zeros((4, 3)), np.zeros((4, 4)))
    with pytest.raises(ValueError, match=r"b: expected shape \(n, 3\) with n >= 1"):
        bidirectional_chamfer(np.zeros((4, 3)), np.zeros((0, 3)))
