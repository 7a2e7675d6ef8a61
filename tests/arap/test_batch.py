"""A batch of frames (B, k, 3) gives what B separate solves give; single solves are stateless."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from poe.arap import SmoothedARAP


def _frames(targets, B, scale, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([targets + scale * rng.normal(size=targets.shape) for _ in range(B)])


def _assert_batch_equals_separate(solver, frames, **kwargs):
    batch = solver.solve(frames, **kwargs)
    assert batch.vertices.shape == (len(frames), solver.n, 3)
    assert batch.rotations.shape == (len(frames), solver.n, 3, 3)
    for b, t in enumerate(frames):
        one = solver.solve(t, **kwargs)
        assert np.abs(batch.vertices[b] - one.vertices).max() <= 1e-10
        assert np.abs(batch.rotations[b] - one.rotations).max() <= 1e-10
        assert batch.iterations[b] == one.iterations and batch.converged[b] == one.converged
        E = batch.energies[b, : one.iterations]
        assert np.allclose(E, one.energies, rtol=1e-9, atol=0)  # differences of large terms
        assert np.isnan(batch.energies[b, one.iterations:]).all()
        if "anderson_rejected" in one.extra:
            assert batch.extra["anderson_rejected"][b] == one.extra["anderson_rejected"]
    return batch


@pytest.mark.parametrize("lam", [0.0, 5e-4])
@pytest.mark.parametrize("anderson", [0, 5])
def test_batch_with_tolerance_equals_separate_solves(capsule, bend, lam, anderson):
    V, F = capsule
    ids, targets = bend(V, shift=(0.5, 0.1, -0.2))
    solver = SmoothedARAP(V, F, ids, lam=lam)
    # frames converge after different numbers of iterations (some leave the batch early)
    frames = _frames(targets, 6, 0.05) * np.linspace(0.2, 1.0, 6)[:, None, None]
    batch = _assert_batch_equals_separate(solver, frames, max_iters=200, tol=1e-7, anderson=anderson)
    assert batch.converged.sum() >= 3 and len(set(batch.iterations.tolist())) > 1


def test_batch_with_fixed_iterations_and_starts(icosphere, bend):
    V, F = icosphere
    ids, targets = bend(V)
    solver = SmoothedARAP(V, F, ids, lam=1e-2)
    frames = _frames(targets, 5, 0.03, seed=1)
    _assert_batch_equals_separate(solver, frames, max_iters=10, tol=0)
    batch = solver.solve(frames, max_iters=10, tol=0)
    assert (batch.iterations == 10).all() and not batch.converged.any()
    # given starts, per frame
    rng = np.random.default_rng(2)
    starts = V[None] + 0.02 * rng.normal(size=(len(frames),) + V.shape)
    batch = solver.solve(frames, max_iters=8, tol=0, initial=starts)
    for b in range(len(frames)):
        one = solver.solve(frames[b], max_iters=8, tol=0, initial=starts[b])
        assert np.abs(batch.vertices[b] - one.vertices).max() <= 1e-10


def test_batch_in_open3d_mode_and_with_a_part_without_handles(icosphere, bend):
    V1, F1 = icosphere
    n = len(V1)
    V = np.vstack([V1, V1 + [5.0, 0.0, 0.0]])
    F = np.vstack([F1, F1 + n])
    ids, targets = bend(V1)
    frames = _frames(targets, 4, 0.05, seed=3)
    for compat in (None, "open3d"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            solver = SmoothedARAP(V, F, ids, compat=compat)
        batch = _assert_batch_equals_separate(solver, frames, max_iters=12, tol=1e-6)
        assert np.array_equal(batch.vertices[:, n:], np.broadcast_to(V[n:], (4, n, 3)))
        assert np.array_equal(batch.unconstrained_ids, np.arange(n, 2 * n))


def test_batch_of_one_is_a_single_solve(capsule, bend):
    V, F = capsule
    ids, targets = bend(V)
    solver = SmoothedARAP(V, F, ids)
    one = solver.solve(targets, max_iters=30)
    batch = solver.solve(targets[None], max_iters=30)
    assert np.abs(batch.vertices[0] - one.vertices).max() <= 1e-12
    assert batch.iterations.tolist() == [one.iterations]


def test_single_solves_are_stateless(icosphere, bend):
    V, F = icosphere
    ids, targets = bend(V)
    solver = SmoothedARAP(V, F, ids)
    first = solver.solve(targets, max_iters=5, tol=0)
    solver.solve(targets * 1.3, max_iters=50)  # something else in between
    solver.solve(_frames(targets, 3, 0.1), max_iters=20)
    again = solver.solve(targets, max_iters=5, tol=0)
    assert np.array_equal(again.vertices, first.vertices)
    assert np.array_equal(again.energies, first.energies)
    # opt-in warm start does depend on the previous call, and reset() restores the cold answer
    warm = solver.solve(targets, max_iters=5, tol=0, warm_start=True)
    assert np.abs(warm.vertices - first.vertices).max() > 1e-9
    solver.reset()
    assert np.array_equal(solver.solve(targets, max_iters=5, tol=0, warm_start=True).vertices, first.vertices)
