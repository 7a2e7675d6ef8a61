"""The single-frame fast path (issue 23 section 6, 2026-12-24): the transposed buffer, one
``csr_matvec`` per coordinate, streams kept as that buffer, results gathered from it."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from poe.arap import SmoothedARAP
from poe.arap.operators import sparse_times_rows


def test_sparse_times_rows_is_the_sparse_product_bit_for_bit():
    rng = np.random.default_rng(0)
    A = sp.random(40, 30, density=0.2, random_state=1, format="csr")
    XT = rng.normal(size=(3, 30))
    assert np.array_equal(sparse_times_rows(A, XT), (A @ XT.T).T)  # oracle: scipy's own product
    # rows that are slices of a wider buffer (what the solver passes), and a strided fallback
    wide = rng.normal(size=(3, 50))
    assert np.array_equal(sparse_times_rows(A, wide[:, 20:]), (A @ wide[:, 20:].T).T)
    strided = rng.normal(size=(3, 60))[:, ::2]
    assert np.array_equal(sparse_times_rows(A, strided), (A @ strided.T).T)
    with pytest.raises(ValueError, match=r"XT: expected 30 columns, got \(3, 29\)"):
        sparse_times_rows(A, XT[:, :29])


def test_streamed_frames_are_consistent_with_the_edge_by_edge_energy(capsule, bend):
    """Every frame of a warm-started stream (state kept as the transposed buffer, results gathered
    from it): handles on their targets, proper rotations, and the reported energy equal to the
    energy evaluated edge by edge (``SmoothedARAP.energy``, independent of the solver's formulas and
    vertex order) of the returned vertices and rotations."""
    V, F = capsule
    ids, targets = bend(V, shift=(0.4, 0.1, -0.2))
    solver = SmoothedARAP(V, F, ids, lam=5e-4)
    for k in range(5):
        frame = V[ids] + (k + 1) / 5 * (targets - V[ids])
        res = solver.solve(frame, warm_start=True, max_iters=200)
        assert res.vertices.flags.c_contiguous and res.rotations.flags.c_contiguous
        np.testing.assert_array_equal(res.vertices[ids], frame)
        np.testing.assert_allclose(np.linalg.det(res.rotations), 1.0, atol=1e-12)
        assert res.energies[-1] == pytest.approx(solver.energy(res.vertices, res.rotations), rel=1e-9)
    # the stream's last frame from the rest pose reaches the same deformation
    cold = solver.solve(frame, max_iters=2000, tol=1e-12)
    assert np.abs(cold.vertices - res.vertices).max() < 1e-3 * np.ptp(V)
