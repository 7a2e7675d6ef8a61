"""The twin's solver caches give what the uncached computations give, bit for bit (issue 23, speed):
the SuperLU column ordering computed once per sparsity pattern, and ``F``, ``det F`` remembered
for the last node positions."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from poe.sim.equilibrium import _Orderings, solve_equilibrium
from poe.sim.fem import ElasticBody

from .test_fem import finger_fem  # noqa: F401  (the module-scoped fixture: default finger, 6 mm tets)


def _tangent(body, x, free):
    _, H = body.gradient_hessian(x)
    idx = np.flatnonzero(free)
    K = H[idx][:, idx].tocsc()
    return (K + sp.identity(K.shape[0], format="csc") * 1e-10).tocsc()


def test_cached_ordering_factorises_bit_for_bit(finger_fem):
    nodes, body, free, _ = finger_fem
    rng = np.random.default_rng(0)
    x1 = nodes + 0.05 * rng.standard_normal(nodes.shape)
    x2 = nodes + 0.05 * rng.standard_normal(nodes.shape)   # same pattern, other values
    M1, M2 = _tangent(body, x1, free), _tangent(body, x2, free)
    b = rng.standard_normal((M1.shape[0], 3))
    cache = _Orderings()
    first = cache.factor(M1)          # computes the ordering
    second = cache.factor(M2)         # reuses it: a natural-order factorisation of the permuted matrix
    assert type(second).__name__ == "_PermutedLU"
    for lu, M in ((first, M1), (second, M2)):
        ref = spla.splu(M, permc_spec="MMD_AT_PLUS_A").solve(b)
        assert lu.solve(b).tobytes() == ref.tobytes()
        assert lu.solve(b[:, 0]).tobytes() == spla.splu(M, permc_spec="MMD_AT_PLUS_A").solve(b[:, 0]).tobytes()
    # another pattern (one entry fewer) is ordered afresh, not with the cached permutation
    M3 = M2.tolil()
    M3[0, 5] = M3[5, 0] = 0.0
    M3 = M3.tocsc()
    M3.eliminate_zeros()
    assert cache.factor(M3).solve(b).tobytes() == spla.splu(M3, permc_spec="MMD_AT_PLUS_A").solve(b).tobytes()


def test_remembered_deformation_gradients_change_nothing(finger_fem):
    nodes, body, free, _ = finger_fem
    tets = body.tets
    fresh = ElasticBody(nodes, tets, 0.5, 0.45)
    rng = np.random.default_rng(1)
    x = nodes + 0.05 * rng.standard_normal(nodes.shape)
    for _ in range(2):  # the second time from the cache
        assert body.energy(x) == fresh.energy(x.copy())
        assert body.min_jacobian(x) == float(np.linalg.det(fresh.deformation_gradients(x)).min())
    g, H = body.gradient_hessian(x)
    g0, H0 = ElasticBody(nodes, tets, 0.5, 0.45).gradient_hessian(x)
    assert g.tobytes() == g0.tobytes() and H.data.tobytes() == H0.data.tobytes()
    x[3, 2] += 0.01  # changed in place: not served from the cache
    assert body.energy(x) == ElasticBody(nodes, tets, 0.5, 0.45).energy(x)


def test_equilibrium_with_caches_equals_a_cold_solve(finger_fem):
    """Two identical solves, the second on warm caches (the ordering and the last F), agree bit for bit."""
    nodes, body, free, cables = finger_fem
    first = solve_equilibrium(body, nodes, free, cables, targets=np.array([2.0, 0.0, 0.0, 0.0]))
    second = solve_equilibrium(body, nodes, free, cables, targets=np.array([2.0, 0.0, 0.0, 0.0]))
    assert first.converged and first.iterations == second.iterations
    assert first.x.tobytes() == second.x.tobytes()
