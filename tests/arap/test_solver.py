"""Default scheme of poe.arap: closed forms, rigid motions, descent, stopping, opt-in warm start."""

from __future__ import annotations

import numpy as np
import pytest

from poe.arap import SmoothedARAP, deform
from poe.arap.polar import fit_rotations_svd
from poe.arap.weights import cotangent_weights, surface_area


def _fan(k=6):
    t = 2 * np.pi * np.arange(k) / k
    V = np.vstack([[0.0, 0.0, 0.0], np.stack([np.cos(t), np.sin(t), np.zeros(k)], axis=1)])
    F = np.array([[0, 1 + j, 1 + (j + 1) % k] for j in range(k)])
    return V, F


@pytest.mark.parametrize("lam", [0.0, 1e-2])
@pytest.mark.parametrize("k", [6, 9])
def test_fan_scaled_about_centre_closed_form(lam, k):
    V, F = _fan(k)
    s = 1.3
    res = deform(V, F, np.arange(1, k + 1), s * V[1:], lam=lam, max_iters=20, tol=0)
    theta = 2 * np.pi / k
    beta = (np.pi - theta) / 2
    # spokes: mean of two cot(beta); ring (boundary) edges: cot(theta), length 2 sin(theta/2)
    rest_sum = 2 * k * (1 / np.tan(beta) + 4 * np.sin(theta / 2) ** 2 / np.tan(theta))
    assert np.allclose(res.vertices[0], 0.0, atol=1e-12)
    assert np.allclose(res.rotations, np.eye(3), atol=1e-12)
    assert res.energies[-1] == pytest.approx((s - 1) ** 2 * rest_sum, rel=1e-12)


def _naive_cells(V, F):
    edges, w = cotangent_weights(V, F)
    nbrs = [dict() for _ in range(len(V))]
    for (i, j), x in zip(edges, w):
        nbrs[i][j] = x
        nbrs[j][i] = x
    return nbrs


def _naive_rotation(V, P, nbrs, k, extra=None):
    S = sum(x * np.outer(V[k] - V[j], P[k] - P[j]) for j, x in nbrs[k].items())
    M = S.T if extra is None else S.T + extra
    return fit_rotations_svd(M[None])[0]


@pytest.mark.parametrize("lam", [0.0, 1e-2])
def test_single_free_vertex_first_iteration(icosphere, lam):
    V, F = icosphere
    rng = np.random.default_rng(4)
    free = 17
    ids = np.setdiff1d(np.arange(len(V)), [free])
    targets = V[ids] * 1.1 + 0.05 * rng.normal(size=(len(ids), 3))
    res = deform(V, F, ids, targets, lam=lam, max_iters=1, tol=0)  # no acceleration in step 1
    nbrs = _naive_cells(V, F)
    P = V.copy()
    P[ids] = targets
    ring = [free, *nbrs[free]]
    R0 = {k: _naive_rotation(V, P, nbrs, k) for k in range(len(V))}
    if lam == 0:
        R = {k: R0[k] for k in ring}
    else:  # one majorised smoothing step: c_kl = (1/|N(k)| + 1/|N(l)|) / 2
        lamA = lam * surface_area(V, F)
        R = {}
        for k in ring:
            c = {l: 0.5 * (1 / len(nbrs[k]) + 1 / len(nbrs[l])) for l in nbrs[k]}
            extra = 2 * lamA * (sum(c.values()) * R0[k] + sum(c[l] * R0[l] for l in c))
            R[k] = _naive_rotation(V, P, nbrs, k, extra)
    num = sum(x * (P[j] + 0.5 * (R[free] + R[j]) @ (V[free] - V[j])) for j, x in nbrs[free].items())
    expected = num / sum(nbrs[free].values())
    assert np.allclose(res.vertices[free], expected, atol=1e-12)
    assert np.array_equal(res.vertices[ids], targets)
    assert np.allclose(res.rotations[free], R[free], atol=1e-10)


@pytest.mark.parametrize("lam", [0.0, 5e-4])
def test_rigid_motion_gives_rigid_result(icosphere, bend, rotation, lam):
    V, F = icosphere
    rng = np.random.default_rng(5)
    Q = rotation(rng)
    t = rng.normal(size=3)
    ids, _ = bend(V)
    solver = SmoothedARAP(V, F, ids, lam=lam)
    moved = V @ Q.T + t
    # exact fixed point
    res = solver.solve(moved[ids], initial=moved, max_iters=3, tol=0)
    assert np.abs(res.vertices - moved).max() < 1e-10
    assert np.abs(res.rotations - Q).max() < 1e-10
    assert abs(res.energies).max() < 1e-12 * solver.energy(V * 2.0, np.broadcast_to(np.eye(3), (len(V), 3, 3)))
    # from the rest pose it converges to the same rigid motion
    res = solver.solve(moved[ids], warm_start=False, max_iters=400, tol=1e-14)
    assert np.abs(res.vertices - moved).max() < 1e-6
    assert res.energies[-1] < 1e-9 * res.energies[0]


@pytest.mark.parametrize("anderson", [0, 5])
@pytest.mark.parametrize("mesh", ["icosphere", "capsule", "open_cylinder"])
@pytest.mark.parametrize("lam", [0.0, 5e-4, 1e-2, 0.3])
def test_energy_never_increases(mesh, lam, anderson, request, bend):
    V, F = request.getfixturevalue(mesh)
    ids, targets = bend(V, shift=(0.6, 0.2, -0.3))
    solver = SmoothedARAP(V, F, ids, lam=lam)
    res = solver.solve(targets, max_iters=60, tol=0, anderson=anderson)
    E = res.energies
    assert len(E) == 60 and res.iterations == 60
    assert np.all(np.diff(E) <= 1e-11 * E[0])
    assert E[-1] < E[0]
    # the reported energy equals a direct edge-by-edge evaluation
    assert E[-1] == pytest.approx(solver.energy(res.vertices, res.rotations), rel=1e-9)
    assert np.array_equal(res.vertices[ids], targets)
    assert np.all(np.isfinite(res.vertices))


def test_rotation_weight_variants_descend(capsule, bend):
    V, F = capsule
    ids, targets = bend(V)
    for rw in ("cotangent", "uniform"):
        solver = SmoothedARAP(V, F, ids, lam=1e-2, rotation_weights=rw)
        res = solver.solve(targets, max_iters=30, tol=0)
        assert np.all(np.diff(res.energies) <= 1e-11 * res.energies[0])
        assert res.energies[-1] == pytest.approx(solver.energy(res.vertices, res.rotations), rel=1e-9)


def test_acceleration_converges_faster(capsule, bend):
    V, F = capsule
    ids, targets = bend(V, shift=(0.8, 0.0, -0.3))
    solver = SmoothedARAP(V, F, ids, lam=5e-4)
    plain = solver.solve(targets, max_iters=2000, tol=1e-8, warm_start=False, anderson=0)
    fast = solver.solve(targets, max_iters=2000, tol=1e-8, warm_start=False)
    assert plain.converged and fast.converged
    assert fast.iterations < plain.iterations / 2
    assert fast.energies[-1] <= plain.energies[-1] * (1 + 1e-6)


def test_tolerance_and_iteration_count(icosphere, bend):
    V, F = icosphere
    ids, targets = bend(V)
    res = deform(V, F, ids, targets, max_iters=7, tol=0)
    assert res.iterations == 7 and len(res.energies) == 7 and not res.converged
    res = deform(V, F, ids, targets, max_iters=500, tol=1e-4)
    assert res.converged and res.iterations < 500
    E = res.energies
    assert E[-2] - E[-1] <= 1e-4 * E[-2]
    assert np.all(E[:-2] - E[1:-1] > 1e-4 * E[:-2])


def test_warm_start_reuses_solution(icosphere, bend):
    V, F = icosphere
    ids, targets = bend(V)
    solver = SmoothedARAP(V, F, ids, lam=5e-4)
    first = solver.solve(targets, max_iters=3000, tol=1e-6)
    assert first.converged
    # a later call does not warm-start unless asked to: the same answer as a fresh solver
    fresh = SmoothedARAP(V, F, ids, lam=5e-4).solve(targets, max_iters=3000, tol=1e-6)
    again = solver.solve(targets, max_iters=3000, tol=1e-6)
    assert np.array_equal(again.vertices, fresh.vertices) and again.iterations == first.iterations
    moved = targets.copy()
    moved[len(ids) // 2:] += [0.01, 0.0, 0.0]
    warm = solver.solve(moved, max_iters=3000, tol=1e-6, warm_start=True)
    cold = solver.solve(moved, max_iters=3000, tol=1e-6)
    assert warm.converged and cold.converged
    assert warm.iterations < cold.iterations / 2
    assert warm.energies[0] < 0.5 * cold.energies[0]
    scale = np.ptp(V, axis=0).max()
    assert np.abs(warm.vertices - cold.vertices).max() < 1e-3 * scale
    assert warm.energies[-1] == pytest.approx(cold.energies[-1], rel=1e-3)


def test_degenerate_targets_never_nan(icosphere, bend):
    V, F = icosphere
    ids, targets = bend(V)
    for t in (np.zeros_like(targets), targets * 1e6, -targets):
        for compat in (None, "open3d"):
            res = deform(V, F, ids, t, lam=1e-2, max_iters=10, tol=0, compat=compat)
            assert np.all(np.isfinite(res.vertices)) and np.all(np.isfinite(res.rotations))
            assert np.all(np.isfinite(res.energies))


def test_streaming_warm_start_and_reset(icosphere, bend):
    V, F = icosphere
    ids, targets = bend(V)
    solver = SmoothedARAP(V, F, ids, lam=5e-4)
    tip = slice(len(ids) // 2, None)
    frames = []
    for k in range(6):  # the tip moves a little each frame
        t = targets.copy()
        t[tip] += [0.005 * k, 0.0, 0.0]
        frames.append(t)
    warm = [solver.solve(t, max_iters=2000, tol=1e-8, warm_start=True) for t in frames]
    assert all(r.converged for r in warm)
    # later frames (extrapolated start) need fewer iterations than the first one
    assert max(r.iterations for r in warm[2:]) < warm[0].iterations
    fresh = SmoothedARAP(V, F, ids, lam=5e-4)
    for t, r in zip(frames, warm):
        cold = fresh.solve(t, max_iters=2000, tol=1e-8, warm_start=False)
        assert np.abs(r.vertices - cold.vertices).max() < 1e-3
        assert r.energies[-1] == pytest.approx(cold.energies[-1], rel=1e-4)
    solver.reset()
    again = solver.solve(frames[0], max_iters=2000, tol=1e-8, warm_start=True)
    assert np.array_equal(again.vertices, warm[0].vertices)
    # stateless default: a cold call after the stream equals the first (cold) frame
    assert np.array_equal(solver.solve(frames[0], max_iters=2000, tol=1e-8).vertices, warm[0].vertices)


def test_cholmod_factorization_gives_the_same_answer(capsule, bend):
    pytest.importorskip("sksparse.cholmod")
    V, F = capsule
    ids, targets = bend(V)
    a = SmoothedARAP(V, F, ids, factorization="splu").solve(targets, max_iters=20, tol=0)
    b = SmoothedARAP(V, F, ids, factorization="cholmod").solve(targets, max_iters=20, tol=0)
    assert np.abs(a.vertices - b.vertices).max() < 1e-9


@pytest.mark.parametrize("mesh", ["capsule", "open_cylinder"])
def test_factorizations_give_the_same_answer(mesh, request, bend):
    V, F = request.getfixturevalue(mesh)
    ids, targets = bend(V)
    # Two settings: the default stopping rule (each solve stops where it converges), and 20 plain
    # local-global iterations with tol=0. Not Anderson with tol=0 far past convergence: there its
    # coefficients are fitted to rounding-level differences, so two factorisations that agree to
    # 1e-15 per linear solve drift apart to ~1e-9 (measured on open_cylinder from iteration 16 on).
    results, plain = {}, {}
    for kind in ("splu", "banded", "auto"):
        solver = SmoothedARAP(V, F, ids, factorization=kind)
        assert solver.factorization == (kind if kind != "auto" else solver.factorization)
        assert solver.factorization in ("splu", "banded")
        results[kind] = solver.solve(targets, max_iters=50)
        plain[kind] = solver.solve(targets, max_iters=20, tol=0, anderson=0)
    for kind in ("banded", "auto"):
        assert results[kind].iterations == results["splu"].iterations
        assert np.abs(results[kind].vertices - results["splu"].vertices).max() < 1e-12
        assert np.abs(plain[kind].vertices - plain["splu"].vertices).max() < 1e-12


def test_operators_match_per_edge_sums(capsule, bend, rotation):
    """B @ Rmat and G @ X of poe.arap.operators against loops over the ordered edges."""
    V, F = capsule
    ids, _ = bend(V)
    rng = np.random.default_rng(3)
    solver = SmoothedARAP(V, F, ids, lam=1e-2)
    ops, n = solver.operators, len(V)
    P = V[ops.perm] + 0.05 * rng.normal(size=V.shape)  # positions in the solver's order
    R = np.stack([rotation(rng) for _ in range(n)])  # (n, 3, 3)
    X = ops.new_buffer()
    X[:n] = P
    ops.rotations_view(X)[...] = R.transpose(1, 2, 0)
    Vp = ops.rest
    edges = ops.iperm[solver.edges]
    w = solver.weights
    nbrs = [[] for _ in range(n)]
    for (i, j), wij in zip(edges, w):
        nbrs[i].append((j, wij))
        nbrs[j].append((i, wij))
    b_ref = np.zeros((n, 3))
    S_ref = np.zeros((n, 3, 3))
    for k in range(n):
        for j, wkj in nbrs[k]:
            e, d = Vp[k] - Vp[j], P[k] - P[j]
            b_ref[k] += 0.5 * wkj * (R[k] + R[j]) @ e
            S_ref[k] += wkj * np.outer(d, e)  # S_k^T
    assert np.abs(ops.B @ X[n:] - b_ref).max() < 1e-12 * max(1.0, np.abs(b_ref).max())
    M = ops.local_view(ops.K @ X[:n]).transpose(2, 0, 1)
    assert np.abs(M - S_ref).max() < 1e-12 * max(1.0, np.abs(S_ref).max())
    # sum_k <R_k, S_k^T> = 2 <P, B R>
    assert np.einsum("kab,kab->", R, S_ref) == pytest.approx(2.0 * np.einsum("ka,ka->", P, b_ref), rel=1e-12)


def test_plain_streaming_extrapolates_from_the_last_rotations(icosphere, bend):
    """With anderson=0 a stream of identical targets stays at the converged solution (the warm
    start and its extrapolation use the rotations of the last solve, not older ones)."""
    V, F = icosphere
    ids, targets = bend(V)
    ref = SmoothedARAP(V, F, ids, lam=5e-4).solve(targets, max_iters=3000, tol=1e-12, warm_start=False)
    solver = SmoothedARAP(V, F, ids, lam=5e-4)
    moved = targets.copy()
    moved[len(ids) // 2:] += [0.05, 0.0, 0.0]
    solver.solve(moved, max_iters=3000, tol=1e-12, anderson=0, warm_start=True)  # a different pose first
    for _ in range(3):
        r = solver.solve(targets, max_iters=3000, tol=1e-12, anderson=0, warm_start=True)
    assert np.abs(r.vertices - ref.vertices).max() < 1e-5
    last = solver.solve(targets, max_iters=1, tol=0, anderson=0, warm_start=True)
    assert np.abs(last.vertices - ref.vertices).max() < 1e-5


def test_every_vertex_a_handle(icosphere):
    V, F = icosphere
    rng = np.random.default_rng(0)
    targets = V + 0.01 * rng.normal(size=V.shape)
    res = SmoothedARAP(V, F, np.arange(len(V))).solve(targets, max_iters=5)
    assert np.array_equal(res.vertices, targets)
    assert np.all(np.isfinite(res.energies))


@pytest.mark.parametrize("columns", [1, 9, 10, 23])
def test_splu_solve_in_column_blocks_equals_a_dense_solve(capsule, bend, columns):
    """SuperLU solves many right-hand sides in blocks of nine columns (see poe.arap.linalg)."""
    V, F = capsule
    ids, _ = bend(V)
    solver = SmoothedARAP(V, F, ids, factorization="splu")
    nf = solver.operators.nf
    L_ff = solver.operators.laplacian_blocks(solver.weights)[0].toarray()
    b = np.random.default_rng(columns).normal(size=(nf, columns))
    x = solver.solve_free(b)
    assert x.shape == (nf, columns)
    assert np.abs(x - np.linalg.solve(L_ff, b)).max() < 1e-9 * np.abs(x).max()


def test_blas_runs_on_one_thread_inside_a_solve_and_gets_its_threads_back(icosphere, bend):
    threadpoolctl = pytest.importorskip("threadpoolctl")
    from poe.arap.linalg import one_blas_thread

    V, F = icosphere
    ids, targets = bend(V)
    solver = SmoothedARAP(V, F, ids)
    seen = []

    def blas_threads():
        return [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]

    with threadpoolctl.threadpool_limits(2, user_api="blas"):
        before = blas_threads()
        solver.solve(targets, max_iters=2, callback=lambda *a: seen.append(blas_threads()))
        with one_blas_thread:  # re-entrant: the inner exit does not restore
            with one_blas_thread:
                pass
            inside = blas_threads()
        assert blas_threads() == before
    assert before and all(t == 2 for t in before)
    assert seen and all(t == 1 for s in seen for t in s) and all(t == 1 for t in inside)


def test_extrapolation_weight_against_hand_cases():
    """``a`` of poe.arap.warm_start: 1 for linear, 0 for none; damped: the handles' new step
    projected on their previous one, clipped to [0, 1] (oracle: hand-computed steps)."""
    from poe.arap.warm_start import extrapolation_weight

    prev, last = np.zeros((3, 2)), np.ones((3, 2))
    for new, a in [(2 * np.ones((3, 2)), 1.0), (1.5 * np.ones((3, 2)), 0.5), (np.ones((3, 2)), 0.0),
                   (np.zeros((3, 2)), 0.0), (3 * np.ones((3, 2)), 1.0)]:
        assert extrapolation_weight("damped", new, last, prev) == pytest.approx(a, abs=1e-15)
    side = last + np.array([[1.0, -1.0], [0.0, 0.0], [0.0, 0.0]])   # a step orthogonal to the last one
    assert extrapolation_weight("damped", side, last, prev) == pytest.approx(0.0, abs=1e-15)
    assert extrapolation_weight("damped", last, last, last) == 0.0   # no previous step
    assert extrapolation_weight("linear", side, last, prev) == 1.0
    assert extrapolation_weight("none", 2 * last, last, prev) == 0.0


def test_damped_extrapolation_starts_a_held_frame_from_the_last_rotations(icosphere, bend):
    """A tip moving at constant speed, then held. On the moving frames damped is linear (a = 1 to
    rounding); from the same stream state (copies of one solver) the held frame's damped start is
    none's (a = 0: the same bits) while linear extrapolates past it, and with three iterations the
    damped frame is closer to the converged answer."""
    import copy

    V, F = icosphere
    ids, targets = bend(V)
    tip = slice(len(ids) // 2, None)
    frames = []
    for k in range(4):
        t = targets.copy()
        t[tip] += [0.05 * k, 0.0, 0.0]
        frames.append(t)
    streams = {m: SmoothedARAP(V, F, ids, lam=5e-4) for m in ("linear", "damped", "none")}
    moving = {m: [s.solve(t, max_iters=3 if k else 200, warm_start=True, extrapolation=m).vertices
                  for k, t in enumerate(frames)] for m, s in streams.items()}
    assert np.abs(moving["damped"][3] - moving["linear"][3]).max() < 1e-9
    assert np.abs(moving["damped"][3] - moving["none"][3]).max() > 1e-6
    held = {m: copy.copy(streams["damped"]).solve(frames[-1], max_iters=3, warm_start=True, extrapolation=m).vertices
            for m in ("linear", "damped", "none")}
    assert np.array_equal(held["damped"], held["none"])
    assert np.abs(held["damped"] - held["linear"]).max() > 1e-6
    ref = SmoothedARAP(V, F, ids, lam=5e-4).solve(frames[-1], max_iters=3000, tol=1e-12).vertices
    assert np.abs(held["damped"] - ref).mean() < np.abs(held["linear"] - ref).mean()
    with pytest.raises(ValueError, match=r"extrapolation: expected one of \['linear', 'damped', 'none'\], got 'cubic'"):
        SmoothedARAP(V, F, ids).solve(targets, warm_start=True, extrapolation="cubic")
