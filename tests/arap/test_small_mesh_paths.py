"""The small-mesh work of issue 23 section 6 (third round): Anderson's small solve by LAPACK directly,
the factorisation in a thread for ``deform``, the operators built after it, the parts from one
direction of each edge. Each against an independent oracle."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from poe.arap import SmoothedARAP, deform
from poe.arap.linalg import AndersonAccelerator, _regularised_solve, factorize
from poe.arap.mesh import connected_parts
from poe.arap.operators import ARAPOperators


def test_regularised_solve_against_numpy_solve():
    rng = np.random.default_rng(0)
    for k in range(1, 6):
        D = rng.normal(size=(k, 40))
        A = D @ D.T
        rhs = rng.normal(size=k)
        reg = 1e-10 * np.trace(A) / k  # the oracle: numpy's solve of the regularised system
        expected = np.linalg.solve(A + reg * np.eye(k), rhs)
        got = _regularised_solve(A.copy(), rhs)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=0)
    # exactly singular even after the regularisation (all zero, trace 0: reg = tiny): None
    assert _regularised_solve(np.zeros((3, 3)), np.ones(3)) is None
    # non-finite solution: None
    assert _regularised_solve(np.array([[np.nan, 0.0], [0.0, 1.0]]), np.ones(2)) is None


def test_single_frame_anderson_step_equals_the_batch_step():
    """step_single (one frame, LAPACK directly) and step (the batch code, frame by frame) give the
    same bits on the same iterates, including after a history wrap-around."""
    rng = np.random.default_rng(1)
    size = 50
    single, batch = AndersonAccelerator(3, 1, size), AndersonAccelerator(3, 2, size)
    x = rng.normal(size=size)
    for it in range(8):
        g = 0.5 * x + 0.1 * np.sin(np.arange(size) + it)
        a = single.step_single(x, g)
        b, ok = batch.step(np.stack([x, x]), np.stack([g, g]))
        if a is None:
            assert not ok.any()
            x = g
            continue
        assert ok.all()
        np.testing.assert_array_equal(a, b[0])
        np.testing.assert_array_equal(a, b[1])
        x = a


def test_deform_factorises_in_background_with_the_same_bits(icosphere):
    V, F = icosphere
    ids = np.array([0, 10, 100, 300, 500])
    targets = V[ids] + np.array([0.3, -0.1, 0.2])
    res = deform(V, F, ids, targets, max_iters=20, tol=0)  # background factorisation
    ref = SmoothedARAP(V, F, ids).solve(targets, max_iters=20, tol=0)  # eager
    np.testing.assert_array_equal(res.vertices, ref.vertices)
    np.testing.assert_array_equal(res.rotations, ref.rotations)
    np.testing.assert_array_equal(res.energies, ref.energies)


def test_background_factorisation_solves_and_reports_a_singular_matrix():
    rng = np.random.default_rng(2)
    A = sp.random(30, 30, density=0.2, random_state=3)
    A = (A @ A.T + sp.eye(30) * 3.0).tocsc()
    b = rng.normal(size=(30, 3))
    solve, name = factorize(A, "splu", background=True)
    assert name == "splu"
    np.testing.assert_allclose(A @ solve(b), b, atol=1e-10)  # oracle: the residual
    singular = sp.csc_matrix(np.diag([1.0, 2.0, 0.0]))
    solve, _ = factorize(singular, "splu", background=True)  # no error until the first solve
    with pytest.raises(ValueError, match="the free-vertex Laplacian is singular"):
        solve(np.ones(3))
    with pytest.raises(ValueError, match="the free-vertex Laplacian is singular"):
        factorize(singular, "splu")  # eager: at once


def test_deferred_operators_equal_eager_ones(capsule):
    V, F = capsule
    solver = SmoothedARAP(V, F, np.arange(10))  # builds with defer=True, then build()
    ops = solver.operators
    args = (V, solver.edges, solver.weights, ops.perm[:ops.nf], ops.perm[ops.nf:], solver.coupling_weights,
            solver.lam * solver.area)
    eager = ARAPOperators(*args)
    for name in ("K", "B", "G"):
        a, b = getattr(ops, name), getattr(eager, name)
        assert (a != b).nnz == 0 and a.shape == b.shape, name


def test_connected_parts_against_scipy_on_the_symmetric_graph():
    rng = np.random.default_rng(4)
    n = 60
    edges = rng.integers(0, n, size=(45, 2))
    edges = edges[edges[:, 0] != edges[:, 1]]  # unsorted, both orientations
    keep = rng.random(len(edges)) > 0.2
    count, labels = connected_parts(n, edges, keep)
    e = edges[keep]
    full = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))
    ref_count, ref_labels = csgraph.connected_components(full.tocsr(), directed=False)
    assert count == ref_count
    # the same partition (label numbers may differ): a bijection between the labels
    pairs = set(zip(labels.tolist(), ref_labels.tolist()))
    assert len(pairs) == count


def test_quaternions_to_rotations_against_scipy_and_in_batch_layout():
    from scipy.spatial.transform import Rotation

    from poe.arap.polar import quaternions_to_rotations

    rng = np.random.default_rng(5)
    q = rng.normal(size=(4, 24))
    q /= np.linalg.norm(q, axis=0)
    R = quaternions_to_rotations(q)
    ref = Rotation.from_quat(np.roll(q.T, -1, axis=1)).as_matrix()  # scipy: (x, y, z, w)
    np.testing.assert_allclose(R.transpose(2, 0, 1), ref, atol=1e-14)
    # a batch (4, B, n) into a strided (3, 3, B, n) view: the same bits entry by entry
    buf = np.zeros((3, 3, 2, 12, 2))
    out = quaternions_to_rotations(q.reshape(4, 2, 12), out=buf[..., 0])
    assert out is not None
    np.testing.assert_array_equal(buf[..., 0].reshape(3, 3, 24), R)
    assert not buf[..., 1].any()
