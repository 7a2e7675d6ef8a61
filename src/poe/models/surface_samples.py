"""Fixed barycentric samples of the finger surface, mapped through deformed vertices.

POE-M's prediction compared with observed clouds is the deformed mesh *surface*, not only
its vertices: :class:`SurfaceSamples` draws ``n`` points once (area-weighted, seeded) on the
rest mesh with :func:`poe.finger.sampling.surface_sample_coords`, and
:meth:`SurfaceSamples.points` maps the same barycentric coordinates through any deformed vertex
array. POE-DeepSoRo's prototype cloud is drawn the same way.
"""

from __future__ import annotations

import numpy as np

from ..finger.sampling import apply_surface_samples, surface_sample_coords

__all__ = ["SurfaceSamples", "envelope_outer_face_mask"]


def envelope_outer_face_mask(envelope) -> np.ndarray:
    """(m,) bool: faces of a :class:`poe.finger.Envelope` off the base disk (outer wall and tip)."""
    V, F = np.asarray(envelope.vertices), np.asarray(envelope.faces)
    return V[F, 2].max(axis=1) > 1e-9


class SurfaceSamples:
    """``n`` seeded, area-weighted points on a triangle mesh, as (face, barycentric) pairs.

    Parameters
    ----------
    vertices : (v, 3) float
        Rest vertices.
    faces : (m, 3) int
    n : int
        Number of samples.
    seed : int
    face_mask : (m,) bool, optional
        Faces allowed to carry samples (all by default).

    Attributes
    ----------
    face_ids : (n,) int64
    barycentric : (n, 3) float64
    """

    def __init__(self, vertices, faces, n: int, *, seed: int = 0, face_mask=None):
        V = np.asarray(vertices, np.float64)
        F = np.asarray(faces, np.int64)
        if V.ndim != 2 or V.shape[1] != 3:
            raise ValueError(f"vertices: expected shape (v, 3), got {V.shape}")
        if F.ndim != 2 or F.shape[1] != 3:
            raise ValueError(f"faces: expected shape (m, 3), got {F.shape}")
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ValueError(f"n: expected an int >= 1, got {n!r}")
        self.face_ids, self.barycentric = surface_sample_coords(V, F, int(n), face_mask=face_mask, seed=seed)
        self._faces = F
        self.n_vertices = len(V)

    def __len__(self) -> int:
        return len(self.face_ids)

    def points(self, vertices) -> np.ndarray:
        """The samples on a mesh with the same faces and ``vertices`` (v, 3): (n, 3) float64."""
        V = np.asarray(vertices, np.float64)
        if V.shape != (self.n_vertices, 3):
            raise ValueError(f"vertices: expected shape ({self.n_vertices}, 3), got {V.shape}")
        return apply_surface_samples(V, self._faces, self.face_ids, self.barycentric)

