"""The twin's FEM remembers ``F`` and ``det F`` for the last node positions (issue 23, speed): what
the uncached computations give, bit for bit."""

from __future__ import annotations

import numpy as np

from poe.sim.equilibrium import solve_equilibrium
from poe.sim.fem import ElasticBody

from .test_fem import finger_fem  # noqa: F401  (the module-scoped fixture: default finger, 6 mm tets)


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
    """Two identical solves, the second starting on a warm cache (the last F), agree bit for bit."""
    nodes, body, free, cables = finger_fem
    first = solve_equilibrium(body, nodes, free, cables, targets=np.array([2.0, 0.0, 0.0, 0.0]))
    second = solve_equilibrium(body, nodes, free, cables, targets=np.array([2.0, 0.0, 0.0, 0.0]))
    assert first.converged and first.iterations == second.iterations
    assert first.x.tobytes() == second.x.tobytes()
