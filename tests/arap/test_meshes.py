"""Meshes that Open3D and libigl deform and poe.arap must deform too (issue 15): non-manifold
edges, several components, very obtuse triangles, boundaries, unreferenced vertices, degenerate
triangles. Every mesh is built here."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from poe.arap import SmoothedARAP
from poe.arap.weights import cotangent_weights


def two_tets_and_a_fin():
    """Two tetrahedra sharing the edge (0, 1), plus a third triangle (0, 1, 6) on that edge: the
    edge has five triangles."""
    V = np.array([[0.0, 0, 0], [1.0, 0.05, 0], [0.45, 0.9, 0.1], [0.55, 0.35, 0.85],
                  [0.5, -0.85, 0.15], [0.4, -0.3, -0.8], [0.6, 0.15, -1.1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3],
                  [0, 1, 4], [0, 4, 5], [1, 5, 4], [0, 5, 1], [0, 1, 6]])
    ids = np.array([0, 2, 4])
    targets = V[ids] + np.array([[0.0, 0, 0], [0.2, 0.1, 0.0], [0.0, -0.1, 0.3]])
    return V, F, ids, targets, np.empty(0, dtype=np.int64)


def _icosphere(level):
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=level)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def two_components():
    """Two separate spheres; only the first has handles."""
    V1, F1 = _icosphere(1)
    n = len(V1)
    V = np.vstack([V1, V1 + [3.0, 0.0, 0.0]])
    F = np.vstack([F1, F1 + n])
    ids = np.concatenate([np.flatnonzero(V1[:, 2] < -0.7), np.flatnonzero(V1[:, 2] > 0.7)])
    targets = V[ids].copy()
    targets[V1[ids, 2] > 0.7] += [0.3, 0.0, 0.1]
    return V, F, ids, targets, np.arange(n, 2 * n)


def sliver_fan(k=8, small=0.05):
    """A closed fan whose ring alternates radius 1 and ``small``: every triangle has an angle of
    about 170 degrees, and the spokes to the far ring vertices get negative cotangent sums."""
    t = np.pi * np.arange(2 * k) / k
    r = np.where(np.arange(2 * k) % 2 == 0, 1.0, small)
    ring = np.stack([r * np.cos(t), r * np.sin(t), 0.1 * np.sin(3 * t)], axis=1)
    V = np.vstack([[0.0, 0.0, 0.05], ring])
    F = np.array([[0, 1 + j, 1 + (j + 1) % (2 * k)] for j in range(2 * k)])
    ids = np.array([1, 5, 11])
    targets = V[ids] + np.array([[0.0, 0.0, 0.2], [0.1, 0.0, 0.0], [0.0, 0.0, -0.1]])
    return V, F, ids, targets, np.empty(0, dtype=np.int64)


def bumpy_disc(m=7):
    """A square grid (a disc with a boundary), slightly bumped; its diagonals face right angles."""
    x, y = np.meshgrid(np.linspace(0, 1, m), np.linspace(0, 1, m), indexing="ij")
    V = np.stack([x.ravel(), y.ravel(), 0.05 * np.sin(3 * x.ravel()) * np.cos(2 * y.ravel())], axis=1)
    idx = np.arange(m * m).reshape(m, m)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
    F = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    ids = np.concatenate([idx[0], idx[-1, [0, m // 2, m - 1]]])
    targets = V[ids].copy()
    targets[m:] += [0.0, 0.0, 0.3]
    return V, F, ids, targets, np.empty(0, dtype=np.int64)


def tet_with_strays():
    """A tetrahedron plus a vertex on no face and a degenerate face (repeated index) on it."""
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [4.0, 4, 4]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3], [4, 4, 0]])
    ids = np.array([0, 1])
    return V, F, ids, V[ids] + [[0.0, 0, 0], [0.2, 0.1, 0]], np.array([4])


MESHES = {"two_tets_and_a_fin": two_tets_and_a_fin, "two_components": two_components,
          "sliver_fan": sliver_fan, "bumpy_disc": bumpy_disc, "tet_with_strays": tet_with_strays}


def _build(make, **kwargs):
    V, F, ids, targets, loose = make()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        solver = SmoothedARAP(V, F, ids, **kwargs)
    return V, F, ids, targets, loose, solver, caught


def test_nonmanifold_edge_weight_is_the_mean_over_its_five_triangles():
    V, F, *_ = two_tets_and_a_fin()
    edges, w = cotangent_weights(V, F, min_weight=None)
    cots = []
    for f in F:
        if 0 in f and 1 in f:
            o = V[[x for x in f if x not in (0, 1)][0]]
            u, v = V[0] - o, V[1] - o
            cots.append(u @ v / np.linalg.norm(np.cross(u, v)))
    assert len(cots) == 5
    k = np.flatnonzero((edges[:, 0] == 0) & (edges[:, 1] == 1))[0]
    assert w[k] == pytest.approx(np.mean(cots), rel=1e-12)


def test_sliver_fan_has_clamped_weights_and_the_default_floor_lifts_them():
    V, F, ids, *_ = sliver_fan()
    _, raw = cotangent_weights(V, F, min_weight=None)
    assert (raw < 0).sum() >= 8
    solver = SmoothedARAP(V, F, ids)
    floor = 1e-4 * np.maximum(raw, 0)[raw > 0].mean()
    assert np.allclose(solver.weights, np.maximum(raw, floor), rtol=1e-12, atol=0)
    assert np.array_equal(SmoothedARAP(V, F, ids, compat="open3d").weights, np.maximum(raw, 0.0))


@pytest.mark.parametrize("name", list(MESHES))
@pytest.mark.parametrize("lam", [0.0, 5e-4, 1e-2])
def test_deforms_with_descending_energy(name, lam):
    V, F, ids, targets, loose, solver, _ = _build(MESHES[name], lam=lam)
    res = solver.solve(targets, max_iters=40, tol=0)
    assert np.isfinite(res.vertices).all() and np.isfinite(res.rotations).all()
    E = res.energies
    assert np.all(np.diff(E) <= 1e-11 * E[0]) and E[-1] < E[0]
    assert E[-1] == pytest.approx(solver.energy(res.vertices, res.rotations), rel=1e-9, abs=1e-14)
    assert np.array_equal(res.vertices[ids], targets)
    moving = np.setdiff1d(np.arange(len(V)), np.concatenate([ids, loose]))
    assert np.abs(res.vertices[moving] - V[moving]).max() > 1e-3  # it did deform


@pytest.mark.parametrize("name", list(MESHES))
def test_handle_less_parts_stay_at_rest_and_are_reported_once(name):
    V, F, ids, targets, loose, solver, caught = _build(MESHES[name])
    part_warnings = [w for w in caught if "have no handle" in str(w.message)]
    assert len(part_warnings) == (1 if loose.size else 0)
    if loose.size:
        assert f"({loose.size} vertices, e.g. {loose[:5].tolist()})" in str(part_warnings[0].message)
    assert np.array_equal(solver.unconstrained_ids, loose)
    for compat in (None, "open3d"):
        s = solver if compat is None else SmoothedARAP(V, F, ids, compat="open3d")
        res = s.solve(targets, max_iters=20)
        assert np.array_equal(res.unconstrained_ids, loose)
        assert np.array_equal(res.vertices[loose], V[loose])
        assert np.allclose(res.rotations[loose], np.eye(3), atol=1e-12)


def test_a_component_without_handles_does_not_change_the_others():
    V, F, ids, targets, loose = two_components()
    keep = np.setdiff1d(np.arange(len(V)), loose)
    # the smoothing term scales with the whole rest area A, twice the first sphere's
    alone = SmoothedARAP(V[keep], F[: len(F) // 2], ids, lam=1e-3).solve(targets, max_iters=30, tol=0)
    with pytest.warns(UserWarning, match=r"handle_ids: 1 part\(s\) of the mesh \(42 vertices"):
        both = SmoothedARAP(V, F, ids, lam=5e-4).solve(targets, max_iters=30, tol=0)
    assert np.abs(both.vertices[keep] - alone.vertices).max() < 1e-12
    assert both.energies[-1] == pytest.approx(alone.energies[-1], rel=1e-12)


def test_degenerate_triangles_are_left_out_with_a_warning():
    V, F, ids, targets, _ = tet_with_strays()
    with pytest.warns(UserWarning, match=r"faces: 1 degenerate triangle\(s\) .* e\.g\. faces \[4\]"):
        solver = SmoothedARAP(V, F, ids)
    ref = SmoothedARAP(V[:4], F[:4], ids)
    assert np.array_equal(solver.edges, ref.edges) and np.allclose(solver.weights, ref.weights, rtol=1e-15)


@pytest.mark.parametrize("name", list(MESHES))
@pytest.mark.parametrize("lam", [0.0, 5e-4])
def test_open3d_mode_matches_open3d_where_open3d_succeeds(name, lam):
    pytest.importorskip("open3d")
    from poe.arap.open3d_compat import open3d_deform

    V, F, ids, targets, loose, solver, _ = _build(MESHES[name], lam=lam, compat="open3d")
    try:
        ref = open3d_deform(V, F, ids, targets, lam=lam, max_iters=15)
    except RuntimeError as exc:  # e.g. Open3D cannot factorise with an unreferenced vertex
        pytest.skip(f"Open3D fails on {name}: {str(exc)[:80]}")
    ours = solver.solve(targets, max_iters=15)
    rows = np.setdiff1d(np.arange(len(V)), loose)  # Open3D's own solve is singular on the others
    assert np.abs(ours.vertices[rows] - ref[rows]).max() <= 1e-9 * np.linalg.norm(np.ptp(V, axis=0))
