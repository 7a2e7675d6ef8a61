"""compat="open3d" against Open3D, and lam = 0 against libigl's spokes ARAP (same process)."""

from __future__ import annotations

import numpy as np
import pytest

from poe.arap import SmoothedARAP, deform


def _handle_sets(V, bend):
    rng = np.random.default_rng(7)
    ids, targets = bend(V)
    yield ids, targets
    ids = np.sort(rng.choice(len(V), size=max(4, len(V) // 20), replace=False))
    yield ids, V[ids] + 0.15 * rng.normal(size=(len(ids), 3))


@pytest.mark.parametrize("mesh", ["icosphere", "capsule", "open_cylinder"])
@pytest.mark.parametrize("lam", [0.0, 5e-4, 1e-2])
def test_open3d_compat_matches_open3d(mesh, lam, request, bend):
    pytest.importorskip("open3d")
    from poe.arap.open3d_compat import open3d_deform

    V, F = request.getfixturevalue(mesh)
    size = np.linalg.norm(np.ptp(V, axis=0))
    for ids, targets in _handle_sets(V, bend):
        solver = SmoothedARAP(V, F, ids, lam=lam, compat="open3d")
        for iters in (1, 10, 50):
            ours = solver.solve(targets, max_iters=iters, tol=1e-3)  # tol is ignored in this mode
            ref = open3d_deform(V, F, ids, targets, lam=lam, max_iters=iters)
            assert ours.iterations == iters
            assert np.abs(ours.vertices - ref).max() <= 1e-6 * size, (mesh, lam, iters)
        # Open3D's energy (uniform rotation weights), evaluated edge by edge
        assert ours.energies[-1] == pytest.approx(solver.energy(ours.vertices, ours.rotations), rel=1e-9)


def test_lam_zero_matches_libigl_spokes(icosphere, bend):
    pytest.importorskip("igl")
    from poe.arap.open3d_compat import libigl_arap

    V, F = icosphere
    size = np.linalg.norm(np.ptp(V, axis=0))
    for ids, targets in _handle_sets(V, bend):
        solver = SmoothedARAP(V, F, ids, lam=0.0)
        for iters in (1, 10, 50):
            # step for step: plain local/global iterations, handles placed first (libigl's order)
            ours = solver.solve(targets, max_iters=iters, tol=0, warm_start=False, anderson=0)
            ref, _ = libigl_arap(V, F, ids, targets, max_iters=iters)
            # libigl fits rotations with a single-precision SVD
            assert np.abs(ours.vertices - ref).max() <= 1e-4 * size, iters
            assert np.abs(ours.vertices - V).max() > 1e-2 * size  # it did deform
        # the accelerated default reaches the same minimum
        ours = solver.solve(targets, max_iters=2000, tol=1e-12, warm_start=False)
        ref, _ = libigl_arap(V, F, ids, targets, max_iters=1500)
        assert ours.converged
        assert np.abs(ours.vertices - ref).max() <= 1e-4 * size


def test_lam_zero_is_open3d_spokes(capsule, bend):
    pytest.importorskip("open3d")
    from poe.arap.open3d_compat import open3d_deform

    V, F = capsule
    ids, targets = bend(V)
    ours = deform(V, F, ids, targets, lam=0.0, max_iters=20, compat="open3d")
    ref = open3d_deform(V, F, ids, targets, max_iters=20, smoothed=False)
    assert np.abs(ours.vertices - ref).max() <= 1e-6 * np.linalg.norm(np.ptp(V, axis=0))
