"""Mesh validation, cotangent edge weights and the cotangent Laplacian.

Conventions (used by the whole of :mod:`poe.arap`)
--------------------------------------------------
* The weight of an undirected edge ``(i, j)`` is the **mean** over its adjacent triangles of the
  cotangent of the angle opposite the edge, clamped below at 0 (Open3D's
  ``ComputeEdgeWeightsCot(min_weight=0)``): ``w_ij = (cot a + cot b) / 2`` for an interior edge and
  ``w_ij = cot a`` (not ``cot a / 2``) for a boundary edge.
* The Laplacian is positive semi-definite: ``L[i, i] = sum_j w_ij`` and ``L[i, j] = -w_ij``, so that
  ``trace(P.T @ L @ P) = sum over undirected edges of w_ij * |p_i - p_j|^2``. On a closed mesh with
  no obtuse angle this is ``-igl.cotmatrix(V, F)``.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

logger = logging.getLogger(__name__)

__all__ = [
    "MeshEdges",
    "validate_mesh",
    "validate_handles",
    "validate_positions",
    "mesh_edges",
    "cotangent_weights",
    "cotangent_laplacian",
    "surface_area",
]


class MeshEdges:
    """Undirected edges of a triangle mesh and the triangles opposite them.

    Attributes
    ----------
    edges : (e, 2) int64
        Undirected edges ``(i, j)`` with ``i < j``, sorted lexicographically.
    edge_of_corner : (m, 3) int64
        ``edge_of_corner[f, c]`` is the index (into ``edges``) of the edge of face ``f`` opposite
        its corner ``c``.
    faces_per_edge : (e,) int64
        Number of faces adjacent to each edge (1 on the boundary, 2 inside).
    """

    def __init__(self, edges: np.ndarray, edge_of_corner: np.ndarray, faces_per_edge: np.ndarray):
        self.edges = edges
        self.edge_of_corner = edge_of_corner
        self.faces_per_edge = faces_per_edge


def validate_positions(name: str, array, rows: int | None = None) -> np.ndarray:
    """Return ``array`` as a C-contiguous ``(rows, 3)`` float64 array of finite numbers.

    Raises
    ------
    ValueError
        If the shape is not ``(rows, 3)`` (``(n, 3)`` when ``rows`` is None) or an entry is NaN/inf.
    """
    arr = np.asarray(array)
    expected = "(n, 3)" if rows is None else f"({rows}, 3)"
    if arr.ndim != 2 or arr.shape[1] != 3 or (rows is not None and arr.shape[0] != rows):
        raise ValueError(f"{name}: expected shape {expected}, got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
        raise ValueError(f"{name}: contains NaN or inf (rows {bad[:10].tolist()})")
    return arr


def validate_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Check a triangle mesh and return it as ``(V (n, 3) float64, F (m, 3) int64)``.

    Raises ``ValueError`` for a wrong shape, NaN/inf coordinates, face indices out of range,
    degenerate triangles (repeated index or zero area), non-manifold edges (shared by more than two
    triangles) and vertices referenced by no triangle.
    """
    V = validate_positions("vertices", vertices)
    n = V.shape[0]
    if n < 3:
        raise ValueError(f"vertices: expected at least 3 vertices, got {n}")
    F = np.asarray(faces)
    if F.ndim != 2 or F.shape[1] != 3 or F.shape[0] == 0:
        raise ValueError(f"faces: expected shape (m, 3) with m >= 1, got {F.shape}")
    if not np.issubdtype(F.dtype, np.integer):
        if np.issubdtype(F.dtype, np.floating) and np.all(np.isfinite(F)) and np.all(F == np.round(F)):
            F = F.astype(np.int64)
        else:
            raise ValueError(f"faces: expected integer indices, got dtype {F.dtype}")
    F = np.ascontiguousarray(F, dtype=np.int64)
    if F.min() < 0 or F.max() >= n:
        raise ValueError(f"faces: index out of range [0, {n}), got min {F.min()} max {F.max()}")
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    if repeated.any():
        raise ValueError(f"faces: degenerate triangles with a repeated vertex: {np.flatnonzero(repeated)[:10].tolist()}")
    double_area = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    scale = max(np.ptp(V, axis=0).max(), np.finfo(float).tiny)
    zero = double_area <= 1e-14 * scale * scale
    if zero.any():
        raise ValueError(f"faces: degenerate triangles with zero area: {np.flatnonzero(zero)[:10].tolist()}")
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    if not used.all():
        raise ValueError(
            f"vertices: {int((~used).sum())} vertices are referenced by no face "
            f"(first {np.flatnonzero(~used)[:10].tolist()}); remove them"
        )
    _edges_with_multiplicity(F, n, check_manifold=True)
    return V, F


def _edges_with_multiplicity(F: np.ndarray, n: int, check_manifold: bool) -> MeshEdges:
    # corner c of face f is opposite the edge (F[f, c+1], F[f, c+2])
    a = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    b = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * n + hi
    uniq, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    if check_manifold and counts.max() > 2:
        bad = uniq[counts > 2]
        pairs = [(int(k // n), int(k % n)) for k in bad[:5]]
        raise ValueError(f"faces: non-manifold edges shared by more than 2 triangles: {pairs}")
    edges = np.stack([uniq // n, uniq % n], axis=1)
    m = F.shape[0]
    edge_of_corner = inverse.reshape(3, m).T.copy()
    return MeshEdges(edges, edge_of_corner, counts)


def mesh_edges(faces: np.ndarray, n: int) -> MeshEdges:
    """Undirected edges of a validated mesh (see :class:`MeshEdges`)."""
    return _edges_with_multiplicity(np.asarray(faces, dtype=np.int64), n, check_manifold=False)


def cotangent_weights(vertices: np.ndarray, faces: np.ndarray, edges: MeshEdges | None = None,
                      min_weight: float | None = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Cotangent edge weights, Open3D convention (mean over adjacent triangles, clamped).

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    edges : MeshEdges, optional
        Precomputed by :func:`mesh_edges`.
    min_weight : float or None
        Weights below it are set to it (Open3D uses 0); None keeps negative weights.

    Returns
    -------
    edges : (e, 2) int64
        Undirected edges ``i < j``.
    weights : (e,) float64
        ``w_ij = (cot a + cot b) / 2`` inside, ``cot a`` on the boundary.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    if edges is None:
        edges = mesh_edges(F, V.shape[0])
    cot = np.empty(F.shape, dtype=np.float64)
    for c in range(3):
        o = V[F[:, c]]
        u = V[F[:, (c + 1) % 3]] - o
        v = V[F[:, (c + 2) % 3]] - o
        cot[:, c] = np.einsum("ij,ij->i", u, v) / np.linalg.norm(np.cross(u, v), axis=1)
    total = np.bincount(edges.edge_of_corner.ravel(), weights=cot.ravel(), minlength=len(edges.edges))
    w = total / edges.faces_per_edge
    if min_weight is not None:
        w = np.maximum(w, min_weight)
    return edges.edges, w


def cotangent_laplacian(n: int, edges: np.ndarray, weights: np.ndarray) -> sp.csr_matrix:
    """Positive semi-definite weighted graph Laplacian ``L = D - W``.

    Returns
    -------
    L : (n, n) scipy.sparse.csr_matrix, float64
        ``L[i, j] = -w_ij`` for an edge, ``L[i, i] = sum_j w_ij``.
    """
    i, j = edges[:, 0], edges[:, 1]
    W = sp.coo_matrix((np.concatenate([weights, weights]), (np.concatenate([i, j]), np.concatenate([j, i]))),
                      shape=(n, n)).tocsr()
    return (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()


def surface_area(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Total area of the triangles (a float)."""
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    return float(0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum())


def validate_handles(handle_ids, n: int) -> np.ndarray:
    """Return handle ids as a ``(k,)`` int64 array; ValueError if empty, out of range or repeated."""
    h = np.asarray(handle_ids)
    if h.ndim != 1:
        raise ValueError(f"handle_ids: expected shape (k,), got {h.shape}")
    if h.size == 0:
        raise ValueError("handle_ids: no handles given; at least one vertex must be fixed")
    if not np.issubdtype(h.dtype, np.integer):
        raise ValueError(f"handle_ids: expected integer indices, got dtype {h.dtype}")
    h = h.astype(np.int64)
    if h.min() < 0 or h.max() >= n:
        raise ValueError(f"handle_ids: index out of range [0, {n}), got min {h.min()} max {h.max()}")
    uniq, counts = np.unique(h, return_counts=True)
    if (counts > 1).any():
        raise ValueError(f"handle_ids: duplicate ids {uniq[counts > 1][:10].tolist()}")
    return h
