"""Deterministic dense samples on the finger surface, at fixed barycentric coordinates.

The same (face, barycentric) pairs applied to any deformed copy of the rest mesh give
corresponding surface points, so meshes can be compared with point clouds at a fixed density.
"""

from __future__ import annotations

import numpy as np
import trimesh

__all__ = ["surface_sample_coords", "apply_surface_samples"]


def surface_sample_coords(vertices: np.ndarray, faces: np.ndarray, n: int, *, face_mask: np.ndarray | None = None,
                          seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted random surface samples, reproducible from ``seed``.

    Parameters
    ----------
    vertices : (v, 3) float
    faces : (m, 3) int
    n : int
        Number of samples.
    face_mask : (m,) bool, optional
        Restrict sampling to these faces (e.g. the outer wall).
    seed : int

    Returns
    -------
    face_ids : (n,) int64
    barycentric : (n, 3) float64, rows sum to 1
    """
    V = np.asarray(vertices, dtype=float)
    F = np.asarray(faces)
    if n < 1:
        raise ValueError(f"n: expected >= 1 samples, got {n}")
    area = trimesh.triangles.area(V[F])
    if face_mask is not None:
        mask = np.asarray(face_mask, bool)
        if mask.shape != (len(F),):
            raise ValueError(f"face_mask: expected shape ({len(F)},), got {mask.shape}")
        area = np.where(mask, area, 0.0)
    if area.sum() <= 0:
        raise ValueError("face_mask selects no faces with positive area")
    rng = np.random.default_rng(seed)
    face_ids = rng.choice(len(F), size=n, p=area / area.sum())
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    bary = np.stack([1 - u - v, u, v], axis=1)
    return face_ids.astype(np.int64), bary


def apply_surface_samples(vertices: np.ndarray, faces: np.ndarray, face_ids: np.ndarray,
                          barycentric: np.ndarray) -> np.ndarray:
    """Points at ``(face_ids, barycentric)`` on a (deformed) mesh.

    Parameters
    ----------
    vertices : (v, 3) or (b, v, 3) float
    faces : (m, 3) int
    face_ids : (n,) int
    barycentric : (n, 3) float

    Returns
    -------
    (n, 3) or (b, n, 3) float
    """
    V = np.asarray(vertices)
    tri = np.asarray(faces)[face_ids]  # (n, 3)
    corners = V[..., tri, :]  # (..., n, 3, 3)
    return np.einsum("...nkd,nk->...nd", corners, barycentric)
