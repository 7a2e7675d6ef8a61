"""Bad input raises ValueError with a message that names the problem."""

from __future__ import annotations

import numpy as np
import pytest

from poe.arap import SmoothedARAP, deform

V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])  # tetrahedron
H = np.array([0, 1])
T = V[H] + 0.1


def test_valid_input_runs():
    assert np.all(np.isfinite(deform(V, F, H, T, max_iters=3).vertices))


@pytest.mark.parametrize(
    "vertices, faces, ids, targets, match",
    [
        (V, np.array([[0, 1, 4]]), H, T, r"faces: index out of range \[0, 4\), got min 0 max 4"),
        (V, np.array([[0, 1, -1]]), H, T, r"faces: index out of range \[0, 4\)"),
        (V, F[:, :2], H, T, r"faces: expected shape \(m, 3\) with m >= 1, got \(4, 2\)"),
        (V, F + 0.5, H, T, r"faces: expected integer indices, got dtype float64"),
        (V[:, :2], F, H, T, r"vertices: expected shape \(n, 3\), got \(4, 2\)"),
        (np.where(V == 1, np.nan, V), F, H, T, r"vertices: contains NaN or inf"),
        (np.where(V == 1, np.inf, V), F, H, T, r"vertices: contains NaN or inf"),
        (V, np.vstack([F, [[0, 0, 1]]]), H, T, r"faces: degenerate triangles with a repeated vertex: \[4\]"),
        (np.vstack([V, [[2.0, 0, 0]]]), np.vstack([F, [[0, 1, 4]]]), H, T,
         r"faces: degenerate triangles with zero area: \[4\]"),
        (np.vstack([V, [[0.0, 0, -1]]]), np.vstack([F, [[0, 1, 4]]]), H, T,
         r"faces: non-manifold edges shared by more than 2 triangles: \[\(0, 1\)\]"),
        (np.vstack([V, [[5.0, 5, 5]]]), F, H, T, r"vertices: 1 vertices are referenced by no face \(first \[4\]\)"),
        (V, F, np.array([], dtype=int), np.zeros((0, 3)), r"handle_ids: no handles given"),
        (V, F, np.array([0, 0]), T, r"handle_ids: duplicate ids \[0\]"),
        (V, F, np.array([0, 4]), T, r"handle_ids: index out of range \[0, 4\), got min 0 max 4"),
        (V, F, np.array([0, -1]), T, r"handle_ids: index out of range"),
        (V, F, np.array([[0, 1]]), T, r"handle_ids: expected shape \(k,\), got \(1, 2\)"),
        (V, F, np.array([0.0, 1.0]), T, r"handle_ids: expected integer indices, got dtype float64"),
        (V, F, H, T[:1], r"handle_positions: expected shape \(2, 3\) \(one row per handle id\), got \(1, 3\)"),
        (V, F, H, T[:, :2], r"handle_positions: expected shape \(2, 3\) \(one row per handle id\), got \(2, 2\)"),
        (V, F, H, np.where(T > 0.5, np.nan, T), r"handle_positions: contains NaN or inf"),
        (V, F, H, np.where(T > 0.5, -np.inf, T), r"handle_positions: contains NaN or inf"),
    ],
)
def test_bad_input_is_a_value_error(vertices, faces, ids, targets, match):
    with pytest.raises(ValueError, match=match):
        deform(vertices, faces, ids, targets)


def test_part_without_handle():
    V2 = np.vstack([V, V + 5.0])
    F2 = np.vstack([F, F + 4])
    with pytest.raises(ValueError, match=r"handle_ids: 1 connected part\(s\) of the mesh .* have no handle"):
        SmoothedARAP(V2, F2, H)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(lam=-1.0), r"lam: expected a finite number >= 0, got -1.0"),
        (dict(lam=np.nan), r"lam: expected a finite number >= 0, got nan"),
        (dict(compat="igl"), r"compat: expected None or 'open3d', got 'igl'"),
        (dict(rotation_weights="x"), r"rotation_weights: expected one of"),
        (dict(factorization="lu"), r"factorization: expected one of \('auto', 'splu', 'banded', 'cholmod'\), got 'lu'"),
    ],
)
def test_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SmoothedARAP(V, F, H, **kwargs)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(max_iters=0), r"max_iters: expected an integer >= 1, got 0"),
        (dict(max_iters=2.5), r"max_iters: expected an integer >= 1, got 2.5"),
        (dict(tol=-1e-3), r"tol: expected a finite number >= 0, got -0.001"),
        (dict(anderson=-1), r"anderson: expected an integer >= 0, got -1"),
        (dict(initial=V[:3]), r"initial: expected shape \(4, 3\), got \(3, 3\)"),
        (dict(initial=np.full_like(V, np.nan)), r"initial: contains NaN or inf"),
    ],
)
def test_bad_solve_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SmoothedARAP(V, F, H).solve(T, **kwargs)


def test_initial_is_rejected_in_open3d_mode():
    with pytest.raises(ValueError, match=r"initial: not supported with compat='open3d'"):
        SmoothedARAP(V, F, H, compat="open3d").solve(T, initial=V)
