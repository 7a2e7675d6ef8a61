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
        (np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]]), F, H, T,
         r"faces: all 4 triangles are degenerate \(zero area or a repeated vertex\)"),
        (V, np.array([[0, 0, 1], [2, 2, 3]]), H, T, r"faces: all 2 triangles are degenerate"),
        (V, np.zeros((0, 3), dtype=int), H, T, r"faces: expected shape \(m, 3\) with m >= 1, got \(0, 3\)"),
        (V[:2], F[:1] % 2, H, T, r"vertices: expected at least 3 vertices, got 2"),
        (V, F, H, T[None, :1], r"handle_positions: expected shape \(B, 2, 3\) with B >= 1 \(one row per handle id\), got \(1, 1, 3\)"),
        (V, F, H, np.zeros((0, 2, 3)), r"handle_positions: expected shape \(B, 2, 3\) with B >= 1"),
        (V, F, H, np.stack([T, np.where(T > 0.5, np.nan, T)]), r"handle_positions: contains NaN or inf \(frames \[1\]\)"),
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


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(lam=-1.0), r"lam: expected a finite number >= 0, got -1.0"),
        (dict(lam=np.nan), r"lam: expected a finite number >= 0, got nan"),
        (dict(weight_floor=-1e-3), r"weight_floor: expected a finite number >= 0, got -0.001"),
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
        (dict(callback=3), r"callback: expected a callable or None, got int"),
    ],
)
def test_bad_solve_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SmoothedARAP(V, F, H).solve(T, **kwargs)


def test_initial_is_rejected_in_open3d_mode():
    with pytest.raises(ValueError, match=r"initial: not supported with compat='open3d'"):
        SmoothedARAP(V, F, H, compat="open3d").solve(T, initial=V)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(warm_start=True), r"warm_start: not available for a batch"),
        (dict(callback=lambda *a: None), r"callback: not available for a batch"),
        (dict(initial=V), r"initial: expected shape \(2, 4, 3\), got \(4, 3\)"),
    ],
)
def test_bad_batch_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SmoothedARAP(V, F, H).solve(np.stack([T, T]), **kwargs)
