"""Cotangent edge weights and the cotangent Laplacian (the mesh helpers are in :mod:`poe.arap.mesh`).

Conventions (used by the whole of :mod:`poe.arap`)
--------------------------------------------------
* The weight of an undirected edge ``(i, j)`` is the **mean** over all its triangles of the
  cotangent of the angle opposite the edge, clamped below at 0 (Open3D's
  ``ComputeEdgeWeightsCot(min_weight=0)``): ``w_ij = (cot a + cot b) / 2`` for an interior edge,
  ``w_ij = cot a`` (not ``cot a / 2``) for a boundary edge, and the sum of all ``t`` cotangents
  divided by ``t`` at a non-manifold edge with ``t`` triangles (every triangle contributes).
* The Laplacian is positive semi-definite: ``L[i, i] = sum_j w_ij`` and ``L[i, j] = -w_ij``, so that
  ``trace(P.T @ L @ P) = sum over undirected edges of w_ij * |p_i - p_j|^2``. On a closed mesh with
  no obtuse angle this is ``-igl.cotmatrix(V, F)``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .mesh import (  # noqa: F401  (re-exported: their historical home)
    MeshEdges,
    mesh_edges,
    surface_area,
    triangle_double_areas,
    validate_handles,
    validate_mesh,
    validate_positions,
)

__all__ = ["cotangent_weights", "cotangent_laplacian"]


def cotangent_weights(vertices: np.ndarray, faces: np.ndarray, edges: MeshEdges | None = None,
                      min_weight: float | None = 0.0, double_areas: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Cotangent edge weights, Open3D convention (mean over adjacent triangles, clamped).

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
        Non-degenerate triangles (see :func:`poe.arap.mesh.usable_faces`).
    edges : MeshEdges, optional
        Precomputed by :func:`poe.arap.mesh.mesh_edges`.
    min_weight : float or None
        Weights below it are set to it (Open3D uses 0); None keeps negative weights.
    double_areas : (m,) float, optional
        :func:`poe.arap.mesh.triangle_double_areas` of ``faces``, when already computed.

    Returns
    -------
    edges : (e, 2) int64
        Undirected edges ``i < j``.
    weights : (e,) float64
        ``w_ij = (cot a + cot b) / 2`` inside, ``cot a`` on the boundary, the mean of all the
        cotangents at a non-manifold edge.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    if edges is None:
        edges = mesh_edges(F, V.shape[0])
    da = triangle_double_areas(V, F) if double_areas is None else double_areas
    # cot of the angle at corner c = <u, v> / |u x v|, and |u x v| is twice the area at every corner
    cot = np.empty(F.shape, dtype=np.float64)
    for c in range(3):
        o = V[F[:, c]]
        cot[:, c] = np.einsum("ij,ij->i", V[F[:, (c + 1) % 3]] - o, V[F[:, (c + 2) % 3]] - o)
    cot /= da[:, None]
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
