"""Cotangent weights and Laplacian against naive per-triangle loops and libigl."""

from __future__ import annotations

import numpy as np
import pytest

from poe.arap.weights import cotangent_laplacian, cotangent_weights, surface_area


def _naive_weights(V, F, clamp=True):
    sums, counts = {}, {}
    for tri in F:
        for c in range(3):
            o, a, b = tri[c], tri[(c + 1) % 3], tri[(c + 2) % 3]
            u, v = V[a] - V[o], V[b] - V[o]
            cos = float(np.dot(u, v))
            sin = float(np.linalg.norm(np.cross(u, v)))
            key = (min(a, b), max(a, b))
            sums[key] = sums.get(key, 0.0) + cos / sin
            counts[key] = counts.get(key, 0) + 1
    out = {k: sums[k] / counts[k] for k in sums}
    if clamp:
        out = {k: max(w, 0.0) for k, w in out.items()}
    return out


@pytest.mark.parametrize("mesh", ["icosphere", "open_cylinder", "capsule"])
def test_weights_match_naive_loop(mesh, request):
    V, F = request.getfixturevalue(mesh)
    edges, w = cotangent_weights(V, F)
    ref = _naive_weights(V, F)
    assert len(edges) == len(ref)
    got = {(int(i), int(j)): float(x) for (i, j), x in zip(edges, w)}
    for k, x in ref.items():
        assert got[k] == pytest.approx(x, rel=1e-12, abs=1e-12)


def test_boundary_edge_gets_full_cotangent():
    # right isoceles triangle: angle at vertex 0 is 90 deg, at 1 and 2 45 deg
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2]])
    edges, w = cotangent_weights(V, F, min_weight=None)
    d = {tuple(e): x for e, x in zip(edges.tolist(), w)}
    assert d[(1, 2)] == pytest.approx(0.0, abs=1e-15)  # cot 90
    assert d[(0, 1)] == pytest.approx(1.0)  # cot 45, not cot 45 / 2
    assert d[(0, 2)] == pytest.approx(1.0)


def test_laplacian_sign_and_scale(icosphere):
    V, F = icosphere
    edges, w = cotangent_weights(V, F)
    L = cotangent_laplacian(len(V), edges, w)
    # positive semi-definite, rows sum to zero, quadratic form = sum over edges
    assert np.allclose(np.asarray(L.sum(axis=1)).ravel(), 0.0, atol=1e-12)
    P = np.random.default_rng(0).normal(size=V.shape)
    quad = np.einsum("ij,ij->", P, L @ P)
    direct = np.sum(w * np.sum((P[edges[:, 0]] - P[edges[:, 1]]) ** 2, axis=1))
    assert quad == pytest.approx(direct, rel=1e-12)
    assert quad > 0


def test_laplacian_is_minus_igl_cotmatrix(icosphere):
    igl = pytest.importorskip("igl")
    V, F = icosphere
    edges, w = cotangent_weights(V, F)
    assert w.min() > 0  # acute icosphere: no clamping, so libigl agrees exactly
    L = cotangent_laplacian(len(V), edges, w)
    C = igl.cotmatrix(V, F)
    assert abs(L + C).max() < 1e-12


def test_surface_area_matches_trimesh(capsule):
    trimesh = pytest.importorskip("trimesh")
    V, F = capsule
    assert surface_area(V, F) == pytest.approx(trimesh.Trimesh(V, F, process=False).area, rel=1e-12)
