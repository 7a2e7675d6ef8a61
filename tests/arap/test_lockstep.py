"""solve_streams: several warm-started streams in lockstep give, frame by frame and bit for bit, what
each stream's own ``solve(..., warm_start=True)`` gives (oracle: the single-frame path), and leave
the same state behind."""

from __future__ import annotations

import numpy as np
import pytest

from poe.arap import SmoothedARAP, solve_streams


def _assert_same(a, b):
    assert a.iterations == b.iterations and a.converged == b.converged
    assert np.array_equal(a.vertices, b.vertices)
    assert np.array_equal(a.rotations, b.rotations)
    assert np.array_equal(a.energies, b.energies)
    assert a.extra == b.extra


def _run(base, seqs, **kwargs):
    """Every frame of ``seqs`` ((T, B, k, 3)) through B own solvers and through B lockstep solvers;
    asserts the results equal; returns them (lockstep) per frame."""
    own = [base.fork() for _ in seqs[0]]
    lock = [base.fork() for _ in seqs[0]]
    out = []
    for frame in seqs:
        want = [s.solve(h, warm_start=True, **kwargs) for s, h in zip(own, frame)]
        got = solve_streams(lock, frame, **kwargs)
        for a, b in zip(want, got):
            _assert_same(a, b)
        out.append(got)
    return out


def _moves(targets, B, T, scale, seed, still=()):
    """T frames of B streams: random walks of the targets (streams in ``still`` keep their start)."""
    rng = np.random.default_rng(seed)
    cur = [targets + 0.1 * rng.normal(size=targets.shape) for _ in range(B)]
    seq = []
    for _ in range(T):
        cur = [c if b in still else c + scale * rng.normal(size=c.shape) for b, c in enumerate(cur)]
        seq.append(np.stack(cur))
    return seq


@pytest.mark.parametrize("extrapolation", ["linear", "damped", "none"])
def test_streams_equal_their_own_warm_solves(capsule, bend, extrapolation):
    V, F = capsule
    ids, targets = bend(V, shift=(0.5, 0.1, -0.2))
    base = SmoothedARAP(V, F, ids, lam=5e-4)
    # stream 2 holds still: after a few frames it converges early and leaves the lockstep
    res = _run(base, _moves(targets, 3, 6, 0.05, seed=1, still=(2,)), max_iters=8, tol=1e-6,
               extrapolation=extrapolation)
    iters = np.array([[r.iterations for r in frame] for frame in res])
    assert (iters[-2:, 2] < iters[-2:, 0]).all()   # the frames stop on their own


def test_streams_with_rejections_and_plain_steps(capsule, bend):
    V, F = capsule
    ids, targets = bend(V, shift=(0.5, 0.1, -0.2))
    base = SmoothedARAP(V, F, ids, lam=0.0)
    res = _run(base, _moves(targets, 3, 5, 0.3, seed=5), max_iters=30, tol=1e-9)
    rejected = np.array([[r.extra["anderson_rejected"] for r in frame] for frame in res])
    assert rejected.sum() >= 3 and (rejected == 0).any()   # streams reject at different iterations
    _run(base, _moves(targets, 2, 3, 0.1, seed=6), max_iters=3, tol=0.0, anderson=0)   # plain steps


def test_mixed_solvers_cold_starts_and_other_meshes(capsule, icosphere, bend):
    """A solver without a previous frame starts from rest (as its own warm call); a solver of another
    mesh is solved on its own; the results keep the order of ``solvers``."""
    V, F = capsule
    ids, targets = bend(V, shift=(0.5, 0.1, -0.2))
    base = SmoothedARAP(V, F, ids, lam=5e-4)
    Vi, Fi = icosphere
    ids_i, t_i = bend(Vi)
    other = SmoothedARAP(Vi, Fi, ids_i, lam=5e-4)
    a, b, o = base.fork(), base.fork(), other.fork()
    ra, rb, ro = base.fork(), base.fork(), other.fork()
    ra.solve(targets, warm_start=True, max_iters=20)
    a.solve(targets, warm_start=True, max_iters=20)   # a has a previous frame, b none
    frame = [targets + 0.05, targets - 0.05, t_i]
    got = solve_streams([a, b, o], frame, max_iters=4)
    want = [s.solve(h, warm_start=True, max_iters=4) for s, h in zip([ra, rb, ro], frame)]
    for x, y in zip(got, want):
        _assert_same(x, y)
    assert got[2].vertices.shape == (len(Vi), 3)
    # the state left behind: the next warm frames agree too
    nxt = [targets + 0.1, targets - 0.1, t_i + 0.02]
    for x, y in zip(solve_streams([a, b, o], nxt, max_iters=4),
                    [s.solve(h, warm_start=True, max_iters=4) for s, h in zip([ra, rb, ro], nxt)]):
        _assert_same(x, y)


def test_validation_quotes_what_is_expected(capsule, bend):
    V, F = capsule
    ids, targets = bend(V)
    s = SmoothedARAP(V, F, ids)
    with pytest.raises(ValueError, match=r"solvers: expected at least one SmoothedARAP"):
        solve_streams([], [])
    with pytest.raises(ValueError, match=r"solvers: expected one solver per stream .* got the same solver twice"):
        solve_streams([s, s], [targets, targets])
    with pytest.raises(ValueError, match=r"handle_positions: expected 2 frames \(one per solver\), got 1"):
        solve_streams([s, s.fork()], [targets])
    with pytest.raises(ValueError, match=rf"handle_positions: expected shape \(2, k, 3\), got \({len(ids)}, 3\)"):
        solve_streams([s, s.fork()], targets)
    with pytest.raises(ValueError, match=rf"handle_positions: expected shape \({len(ids)}, 3\), got \(1, {len(ids)}, 3\)"):
        solve_streams([s, s.fork()], [targets[None], targets[None]])
    with pytest.raises(ValueError, match=r"extrapolation: expected one of"):
        solve_streams([s, s.fork()], [targets, targets], extrapolation="cubic")
