"""Validation of triangle surface meshes (watertight, manifold, oriented, non-degenerate)."""

from __future__ import annotations

import numpy as np
import trimesh

__all__ = ["edge_face_counts", "check_surface_mesh"]


def edge_face_counts(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unique undirected edges and how many faces use each.

    Parameters
    ----------
    faces : (m, 3) int

    Returns
    -------
    edges : (e, 2) int64, sorted vertex pairs
    counts : (e,) int64
    """
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.sort(e, axis=1)
    edges, counts = np.unique(e, axis=0, return_counts=True)
    return edges, counts


def check_surface_mesh(vertices: np.ndarray, faces: np.ndarray, *, min_area: float = 1e-8) -> None:
    """Raise ``ValueError`` unless the mesh is a closed, oriented 2-manifold without degenerate faces.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    min_area : float
        Smallest allowed triangle area (in squared input units).
    """
    V = np.asarray(vertices)
    F = np.asarray(faces)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"vertices: expected shape (n, 3), got {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"faces: expected shape (m, 3), got {F.shape}")
    if not np.all(np.isfinite(V)):
        raise ValueError("vertices: contain NaN or inf")
    if F.size and (F.min() < 0 or F.max() >= len(V)):
        raise ValueError(f"faces: indices must be in [0, {len(V)}), got [{F.min()}, {F.max()}]")
    area = trimesh.triangles.area(V[F])
    bad = np.flatnonzero(area < min_area)
    if bad.size:
        raise ValueError(f"faces: {bad.size} degenerate triangles (area < {min_area}), first is face {bad[0]}")
    _, counts = edge_face_counts(F)
    if np.any(counts != 2):
        raise ValueError(
            f"mesh is not watertight/manifold: {(counts == 1).sum()} boundary edges, "
            f"{(counts > 2).sum()} edges shared by more than two faces")
    # Oriented: each directed edge appears exactly once.
    d = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    if len(np.unique(d, axis=0)) != len(d):
        raise ValueError("mesh is not consistently oriented (a directed edge appears twice)")
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    if not used.all():
        raise ValueError(f"mesh has {(~used).sum()} unreferenced vertices")
    vol = trimesh.Trimesh(V, F, process=False).volume
    if vol <= 0:
        raise ValueError(f"mesh is oriented inward (signed volume {vol:.3g} <= 0)")
