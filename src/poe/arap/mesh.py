"""The small, dependency-free triangle-mesh helpers of :mod:`poe.arap`, all in this one module.

(``poe.arap`` uses only numpy and scipy; elsewhere poe uses trimesh for geometry.) Input
validation, triangle areas, undirected edges with the triangles around them, and connected parts.

What counts as invalid input (a ``ValueError`` naming the problem): wrong shapes or dtypes, NaN or
inf, face indices out of range, a mesh whose triangles all have zero area, and (in
:func:`validate_handles`) out-of-range or duplicate handle ids. Everything else that Open3D or
libigl deform is accepted: non-manifold edges (any number of triangles on an edge), several
components, boundaries, vertices referenced by no triangle, and single degenerate triangles
(repeated index or zero area), which :func:`usable_faces` leaves out of the weights.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

__all__ = [
    "MeshEdges",
    "validate_positions",
    "validate_mesh",
    "prepare_mesh",
    "validate_handles",
    "triangle_double_areas",
    "surface_area",
    "usable_faces",
    "mesh_edges",
    "connected_parts",
    "edge_graph",
]


class MeshEdges:
    """Undirected edges of a triangle mesh and the triangles around them.

    Attributes
    ----------
    edges : (e, 2) int64
        Undirected edges ``(i, j)`` with ``i < j``, sorted lexicographically.
    edge_of_corner : (m, 3) int64
        ``edge_of_corner[f, c]`` is the index (into ``edges``) of the edge of face ``f`` opposite
        its corner ``c``.
    faces_per_edge : (e,) int64
        Number of faces on each edge (1 on a boundary, 2 inside a manifold, more at a
        non-manifold edge).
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
        If the shape is not ``(rows, 3)`` (``(n, 3)`` when ``rows`` is None), the dtype is not real
        or an entry is NaN/inf.
    """
    arr = np.asarray(array)
    expected = "(n, 3)" if rows is None else f"({rows}, 3)"
    if arr.ndim != 2 or arr.shape[1] != 3 or (rows is not None and arr.shape[0] != rows):
        raise ValueError(f"{name}: expected shape {expected}, got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
        raise ValueError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if not np.isfinite(arr).all():
        bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
        raise ValueError(f"{name}: contains NaN or inf (rows {bad[:10].tolist()})")
    return arr


def validate_mesh(vertices, faces) -> tuple[np.ndarray, np.ndarray]:
    """Check shapes, dtypes and index ranges; return ``(V (n, 3) float64, F (m, 3) int64)``.

    Raises ``ValueError`` for a wrong shape or dtype, NaN/inf coordinates, face indices out of range
    and a mesh whose triangles all have zero area (see :func:`usable_faces`).
    """
    V, F, *_ = prepare_mesh(vertices, faces)
    return V, F


def prepare_mesh(vertices, faces):
    """:func:`validate_mesh` and :func:`usable_faces` in one pass.

    Returns
    -------
    V : (n, 3) float64
    F : (m, 3) int64
        All the faces given.
    kept : (m', 3) int64
        The non-degenerate ones.
    kept_double_areas : (m',) float64
    dropped : (m - m',) int64
        Indices of the degenerate faces.
    """
    V = validate_positions("vertices", vertices)
    n = V.shape[0]
    if n < 3:
        raise ValueError(f"vertices: expected at least 3 vertices, got {n}")
    F = np.asarray(faces)
    if F.ndim != 2 or F.shape[1] != 3 or F.shape[0] == 0:
        raise ValueError(f"faces: expected shape (m, 3) with m >= 1, got {F.shape}")
    if not np.issubdtype(F.dtype, np.integer):
        if np.issubdtype(F.dtype, np.floating) and np.isfinite(F).all() and (F == np.round(F)).all():
            F = F.astype(np.int64)
        else:
            raise ValueError(f"faces: expected integer indices, got dtype {F.dtype}")
    F = np.ascontiguousarray(F, dtype=np.int64)
    lo, hi = int(F.min()), int(F.max())
    if lo < 0 or hi >= n:
        raise ValueError(f"faces: index out of range [0, {n}), got min {lo} max {hi}")
    kept, da, dropped = usable_faces(V, F)
    return V, F, kept, da, dropped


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
    s = np.sort(h)
    dup = s[1:][s[1:] == s[:-1]]
    if dup.size:
        raise ValueError(f"handle_ids: duplicate ids {np.unique(dup)[:10].tolist()}")
    return h


def triangle_double_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``(m,)`` twice the area of each triangle, ``|(v1 - v0) x (v2 - v0)|``."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    c = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    return np.sqrt(np.einsum("ij,ij->i", c, c))


def surface_area(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Total area of the triangles (a float)."""
    return float(0.5 * triangle_double_areas(vertices, faces).sum())


def usable_faces(V: np.ndarray, F: np.ndarray, double_areas: np.ndarray | None = None):
    """Split off the degenerate triangles (a repeated index, or zero area up to rounding).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    double_areas : (m,) float64, optional
        :func:`triangle_double_areas`, when already computed.

    Returns
    -------
    kept : (m', 3) int64
        The non-degenerate triangles, in their order.
    kept_double_areas : (m',) float64
    dropped : (m - m',) int64
        Indices (into ``F``) of the degenerate ones.

    Raises
    ------
    ValueError
        If every triangle is degenerate.
    """
    da = triangle_double_areas(V, F) if double_areas is None else double_areas
    scale = max(float(np.ptp(V, axis=0).max()), np.finfo(float).tiny)
    bad = (da <= 1e-14 * scale * scale) | (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 0] == F[:, 2])
    if not bad.any():
        return F, da, np.empty(0, dtype=np.int64)
    if bad.all():
        raise ValueError(f"faces: all {len(F)} triangles are degenerate (zero area or a repeated vertex)")
    return F[~bad], da[~bad], np.flatnonzero(bad)


def mesh_edges(faces: np.ndarray, n: int) -> MeshEdges:
    """Undirected edges of the triangles ``faces (m, 3)`` over ``n`` vertices (:class:`MeshEdges`)."""
    F = np.asarray(faces, dtype=np.int64)
    # corner c of face f is opposite the edge (F[f, c+1], F[f, c+2])
    a = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    b = np.concatenate([F[:, 2], F[:, 0], F[:, 1]])
    key = np.minimum(a, b) * n + np.maximum(a, b)
    uniq, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    edges = np.stack([uniq // n, uniq % n], axis=1)
    return MeshEdges(edges, inverse.reshape(3, len(F)).T.copy(), counts)


def connected_parts(n: int, edges: np.ndarray, connects: np.ndarray | None = None) -> tuple[int, np.ndarray]:
    """Connected parts of the graph on ``n`` vertices with the undirected ``edges (e, 2)`` (only
    those where ``connects (e,) bool`` is true, when given); returns ``(count, labels (n,))``.
    A vertex on no such edge is a part of its own."""
    e = edges if connects is None else edges[connects]
    rows, cols = e[:, 0], e[:, 1]
    if len(rows) > 1 and not np.all(rows[1:] >= rows[:-1]):  # mesh_edges gives them sorted
        order = np.argsort(rows, kind="stable")
        rows, cols = rows[order], cols[order]
    # one direction of each edge is enough for undirected parts; csr rows need only be grouped
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
    graph = sp.csr_matrix((np.ones(len(rows)), cols, indptr), shape=(n, n))
    count, labels = csgraph.connected_components(graph, directed=False)
    return int(count), labels


def edge_graph(n: int, edges: np.ndarray) -> sp.csr_matrix:
    """``(n, n)`` csr with a one at both ``(i, j)`` and ``(j, i)`` of each of the distinct
    ``edges (e, 2)``, columns sorted in each row: scipy's canonical csr of those entries, assembled
    directly (no COO conversion, no duplicate summing). The order matters where it is used for
    reverse Cuthill-McKee, whose ties it breaks (and so the fill of the factorisation)."""
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    order = np.argsort(rows * n + cols)
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=indptr[1:])
    return sp.csr_matrix((np.ones(len(rows)), cols[order], indptr), shape=(n, n))
