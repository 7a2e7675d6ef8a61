"""Points embedded in a tetrahedral mesh with barycentric coordinates.

The twin solves the FEM on a coarse tet mesh and carries the fine rest surface mesh (and the
tendon channels, microphones, ...) along with it: each point is a fixed linear combination of
the nodes of the tet that contains it (or of the nearest tet, extrapolated, for points slightly
outside the faceted volume).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

__all__ = ["barycentric_coordinates", "embed_points", "smooth_weights"]


def barycentric_coordinates(nodes: np.ndarray, tets: np.ndarray, tet_ids: np.ndarray,
                            points: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of ``points`` (k, 3) in tets ``tet_ids`` (k,); returns (k, 4)."""
    X = nodes[tets[tet_ids]]                                  # (k, 4, 3)
    T = np.transpose(X[:, 1:] - X[:, :1], (0, 2, 1))          # (k, 3, 3)
    b = np.linalg.solve(T, (points - X[:, 0])[..., None])[..., 0]
    return np.concatenate([1.0 - b.sum(axis=1, keepdims=True), b], axis=1)


def embed_points(nodes: np.ndarray, tets: np.ndarray, points: np.ndarray, candidates: int = 24) -> sp.csr_matrix:
    """Interpolation matrix ``W`` (k, p) with ``W @ nodes ~= points``.

    Each point gets the barycentric coordinates of the containing tet; a point outside the
    mesh uses the candidate tet (among the ``candidates`` nearest by centroid) whose smallest
    barycentric coordinate is largest, i.e. it is extrapolated linearly from the nearest tet.

    Parameters
    ----------
    nodes : (p, 3) float
    tets : (q, 4) int
    points : (k, 3) float
    candidates : int

    Returns
    -------
    W : (k, p) scipy.sparse.csr_matrix, rows sum to 1 and ``W @ nodes`` reproduces ``points``.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points: expected shape (k, 3), got {points.shape}")
    centroids = nodes[tets].mean(axis=1)
    n_cand = min(candidates, len(tets))
    _, cand = cKDTree(centroids).query(points, k=n_cand)
    cand = cand.reshape(len(points), n_cand)
    k = len(points)
    bary = barycentric_coordinates(nodes, tets, cand.ravel(), np.repeat(points, n_cand, axis=0))
    bary = bary.reshape(k, n_cand, 4)
    score = bary.min(axis=2)
    best = np.argmax(score, axis=1)
    tet_ids = cand[np.arange(k), best]
    w = bary[np.arange(k), best]
    rows = np.repeat(np.arange(k), 4)
    return sp.csr_matrix((w.ravel(), (rows, tets[tet_ids].ravel())), shape=(k, len(nodes)))


def smooth_weights(nodes: np.ndarray, centre: np.ndarray, radius: float) -> sp.csr_matrix:
    """A (1, p) averaging row over the nodes within ``radius`` of ``centre`` (Gaussian weights).

    Used to spread a tendon anchor over a small region so that the elements near it do not invert.
    """
    d = np.linalg.norm(nodes - centre, axis=1)
    ids = np.flatnonzero(d < radius)
    if ids.size < 4:
        ids = np.argsort(d)[:4]
    w = np.exp(-(d[ids] / radius) ** 2)
    w /= w.sum()
    return sp.csr_matrix((w, (np.zeros_like(ids), ids)), shape=(1, len(nodes)))
