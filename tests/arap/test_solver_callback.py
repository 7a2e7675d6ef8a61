import numpy as np
import pytest
import trimesh

from poe.arap import SmoothedARAP


def test_callback_sees_every_iterate_and_the_reported_energies():
    mesh = trimesh.creation.icosphere(subdivisions=2)
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    handles = np.array([0, 5, 17, 40])
    targets = V[handles] + np.array([[0.3, 0, 0], [0, 0.2, 0], [0, 0, -0.2], [0.1, 0.1, 0]])
    seen = []
    solver = SmoothedARAP(V, F, handles, lam=1e-2)
    res = solver.solve(targets, max_iters=12, tol=0, callback=lambda it, P, E: seen.append((it, P.copy(), E)))
    assert [s[0] for s in seen] == list(range(1, 13))
    np.testing.assert_allclose([s[2] for s in seen], res.energies)
    np.testing.assert_allclose(seen[-1][1], res.vertices)
    # The k-th iterate equals the result of a fresh k-iteration solve (oracle: the solver itself, restarted).
    fresh = SmoothedARAP(V, F, handles, lam=1e-2).solve(targets, max_iters=5, tol=0)
    np.testing.assert_allclose(seen[4][1], fresh.vertices, atol=1e-12)
    with pytest.raises(ValueError, match="callback: expected a callable"):
        solver.solve(targets, callback=3)


def test_a_solve_started_from_the_callback_does_not_disturb_the_outer_one():
    """The single-frame accelerator's work arrays are reused between solves, never shared by two
    running ones: a nested solve (from the callback) gets its own."""
    mesh = trimesh.creation.icosphere(subdivisions=2)
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    handles = np.array([0, 5, 17, 40])
    targets = V[handles] + np.array([[0.3, 0, 0], [0, 0.2, 0], [0, 0, -0.2], [0.1, 0.1, 0]])
    solver = SmoothedARAP(V, F, handles, lam=1e-2)
    alone = solver.solve(targets, max_iters=30, tol=0)
    inner = []
    nested = solver.solve(targets, max_iters=30, tol=0,
                          callback=lambda it, P, E: inner.append(solver.solve(-targets, max_iters=5, tol=0)))
    np.testing.assert_array_equal(nested.vertices, alone.vertices)
    assert len(inner) == 30
    np.testing.assert_array_equal(inner[-1].vertices, solver.solve(-targets, max_iters=5, tol=0).vertices)
