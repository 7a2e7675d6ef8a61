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
    """Frame by frame, the batch is bit for bit what a separate solve gives (same iterations,
    energies, Anderson decisions, positions and rotations)."""
    batch = solver.solve(frames, **kwargs)
    assert batch.vertices.shape == (len(frames), solver.n, 3)
    assert batch.rotations.shape == (len(frames), solver.n, 3, 3)
    for b, t in enumerate(frames):
        one = solver.solve(t, **kwargs)
        assert batch.iterations[b] == one.iterations and batch.converged[b] == one.converged
        assert np.array_equal(batch.vertices[b], one.vertices)
        assert np.array_equal(batch.rotations[b], one.rotations)
        assert np.array_equal(batch.energies[b, : one.iterations], one.energies)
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
    if anderson and lam == 0.0:  # some frames reject accelerated steps, others not: their histories differ
        rejected = batch.extra["anderson_rejected"]
        assert (rejected > 0).any() and (rejected == 0).any()


def test_batch_with_many_rejections_equals_separate_solves(capsule, bend):
    V, F = capsule
    ids, targets = bend(V, shift=(0.5, 0.1, -0.2))
    solver = SmoothedARAP(V, F, ids, lam=5e-4)
    frames = _frames(targets, 6, 0.3, seed=5)  # large random moves: many safeguard rejections
    batch = _assert_batch_equals_separate(solver, frames, max_iters=200, tol=1e-9)
    assert batch.extra["anderson_rejected"].max() >= 5 and len(set(batch.iterations.tolist())) >= 4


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
        assert np.array_equal(batch.vertices[b], one.vertices)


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
    assert np.array_equal(batch.vertices[0], one.vertices)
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


_THREADS_SCRIPT = """
import hashlib, json, numpy as np, trimesh
import poe.arap.solver
from poe.arap import SmoothedARAP
poe.arap.solver._FRAME_BY_FRAME_VERTICES = 10**9  # the batch path itself (else frame by frame at this size)
m = trimesh.creation.icosphere(subdivisions=4)  # 2,562 vertices: SuperLU (not banded), several groups
V, F = np.asarray(m.vertices), np.asarray(m.faces)
rng = np.random.default_rng(0)
ids = rng.choice(len(V), 5, replace=False)
solver = SmoothedARAP(V, F, ids)
frames = np.stack([V[ids] + 0.3 * rng.normal(size=(5, 3)) for _ in range(6)])
batch = solver.solve(frames)  # default tol
sep = [solver.solve(f) for f in frames]
print(json.dumps({
    "batch_iterations": batch.iterations.tolist(), "separate_iterations": [r.iterations for r in sep],
    "max_diff": max(float(np.abs(batch.vertices[b] - r.vertices).max()) for b, r in enumerate(sep)),
    "identical": all(np.array_equal(batch.vertices[b], r.vertices) and np.array_equal(batch.rotations[b], r.rotations)
                     for b, r in enumerate(sep)),
    "sha": hashlib.sha256(batch.vertices.tobytes() + batch.rotations.tobytes()).hexdigest(),
}))
"""


def test_batch_equals_separate_solves_at_any_thread_setting():
    """Issue 23 section 6's case (icosphere(4), 5 handles, default tol), in fresh processes with
    OMP_NUM_THREADS=1 and unset: the batch equals the separate solves bit for bit, with the same
    iterations per frame, and neither depends on the thread setting."""
    import json
    import os
    import subprocess
    import sys

    runs = {}
    for threads in ("1", None):
        env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
        if threads is not None:
            env["OMP_NUM_THREADS"] = threads
        out = subprocess.run([sys.executable, "-c", _THREADS_SCRIPT], capture_output=True, text=True,
                             env=env, timeout=600)
        assert out.returncode == 0, out.stderr
        runs[threads] = r = json.loads(out.stdout.strip().splitlines()[-1])
        assert r["batch_iterations"] == r["separate_iterations"]
        assert r["identical"] and r["max_diff"] == 0.0
    assert runs["1"]["sha"] == runs[None]["sha"]
    assert runs["1"]["batch_iterations"] == runs[None]["batch_iterations"]


@pytest.mark.parametrize("with_initial", [False, True])
def test_large_frames_solved_one_by_one_equal_the_batch_path(icosphere, bend, monkeypatch, with_initial):
    """From ``_FRAME_BY_FRAME_VERTICES`` on, a batch runs its frames on the single-frame path: the
    same result, field by field, as the batch path, and the warm-start state is left alone."""
    import poe.arap.solver as S

    V, F = icosphere
    ids, targets = bend(V, shift=(0.5, 0.1, -0.2))
    solver = SmoothedARAP(V, F, ids, lam=5e-4)
    frames = _frames(targets, 4, 0.05, seed=3) * np.linspace(0.2, 1.0, 4)[:, None, None]
    initial = np.stack([V + 0.01 * b for b in range(4)]) if with_initial else None
    monkeypatch.setattr(S, "_FRAME_BY_FRAME_VERTICES", 10**9)
    ref = solver.solve(frames, initial=initial, max_iters=30)
    first = solver.solve(frames[0], warm_start=True, max_iters=30)
    monkeypatch.setattr(S, "_FRAME_BY_FRAME_VERTICES", 1)
    got = solver.solve(frames, initial=initial, max_iters=30)
    assert np.array_equal(got.iterations, ref.iterations) and (got.iterations < 30).any()
    for name in ("vertices", "rotations", "energies", "converged"):
        assert np.array_equal(getattr(got, name), getattr(ref, name), equal_nan=name == "energies"), name
    assert np.array_equal(got.extra["anderson_rejected"], ref.extra["anderson_rejected"])
    # the stream continues from `first`, as if the batch had not been solved in between
    solver2 = SmoothedARAP(V, F, ids, lam=5e-4)
    solver2.solve(frames[0], warm_start=True, max_iters=30)
    assert np.array_equal(solver.solve(frames[1], warm_start=True, max_iters=30).vertices,
                          solver2.solve(frames[1], warm_start=True, max_iters=30).vertices)
    assert first.iterations > 0
    with pytest.raises(ValueError, match=r"initial: expected shape \(4, %d, 3\)" % len(V)):
        solver.solve(frames, initial=V)
