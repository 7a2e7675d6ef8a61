"""Frictionless penalty contact between the arm's rigid end-effector and embedded surface points.

The end-effector is a sphere or a capsule: all points within ``radius`` of a segment ``a``-``b``
(``a == b``: a sphere).  Energy ``k/2 * sum_i max(0, R - dist(p_i, ab))^2`` over the embedded
outer-surface points ``p_i``; the Hessian keeps the (positive semi-definite) normal part
``k n n^T`` (Gauss-Newton).  The contact is frictionless: the force on each point is along the
normal from the probe's axis (docs/sim.md says why).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .tendons import block_diagonal

__all__ = ["ProbeContact", "SphereContact", "probe_centre", "segment_distance", "first_touch"]


def probe_centre(surface_point: np.ndarray, inward_direction: np.ndarray, radius: float, depth: float) -> np.ndarray:
    """Centre (3,) of a sphere of ``radius`` pushed ``depth`` mm past ``surface_point`` along ``inward_direction``."""
    n = np.asarray(inward_direction, dtype=float)
    n = n / np.linalg.norm(n)
    return np.asarray(surface_point, dtype=float) + n * (depth - radius)


def segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distances (k,) of ``points`` (k, 3) to the segment ``a``-``b`` and the offsets (k, 3) from it."""
    a = np.asarray(a, dtype=float)
    ab = np.asarray(b, dtype=float) - a
    L2 = float(ab @ ab)
    t = np.zeros(len(points)) if L2 == 0 else np.clip((points - a) @ ab / L2, 0.0, 1.0)
    d = points - (a[None, :] + t[:, None] * ab[None, :])
    return np.linalg.norm(d, axis=1), d


def first_touch(points: np.ndarray, start: np.ndarray, direction: np.ndarray, radius: float,
                axis: np.ndarray | None = None, half_length: float = 0.0, spacing: float = 0.5) -> float | None:
    """Travel ``s`` (mm) along ``direction`` from ``start`` at which the probe first touches ``points`` (k, 3).

    The probe is the sphere (``axis`` None) or capsule of ``radius`` centred at ``start + s * direction``;
    a capsule is treated as spheres every ``spacing`` mm along its axis.  None if it never touches.
    """
    u = np.asarray(direction, dtype=float)
    u = u / np.linalg.norm(u)
    centres = np.asarray(start, dtype=float)[None, :]
    if axis is not None and half_length > 0:
        n = max(2, int(np.ceil(2 * half_length / spacing)) + 1)
        centres = centres + np.linspace(-half_length, half_length, n)[:, None] * np.asarray(axis, float)[None, :]
    best = np.inf
    for c in centres:
        w = points - c[None, :]
        along = w @ u
        perp2 = np.einsum("ij,ij->i", w, w) - along**2
        ok = (perp2 <= radius**2) & (along > 0)
        if ok.any():
            best = min(best, float(np.min(along[ok] - np.sqrt(radius**2 - perp2[ok]))))
    return None if not np.isfinite(best) else best


@dataclass
class ProbeContact:
    """A rigid sphere (``a == b``) or capsule pushing embedded surface points.

    Attributes
    ----------
    W : (k, p) csr_matrix
        Embedding of the contact-capable surface points in the FEM nodes.
    a, b : (3,) float
        Ends of the probe's axis (mm).
    radius : float
        mm.
    stiffness : float
        Penalty stiffness per point, N/mm.
    """

    W: sp.csr_matrix
    a: np.ndarray
    b: np.ndarray
    radius: float
    stiffness: float = 5.0

    def _gaps(self, x: np.ndarray):
        p = self.W @ x
        dist, d = segment_distance(p, self.a, self.b)
        pen = self.radius - dist
        active = np.flatnonzero(pen > 0)
        return d, dist, pen, active

    def energy(self, x: np.ndarray) -> float:
        _, _, pen, active = self._gaps(x)
        return float(0.5 * self.stiffness * np.sum(pen[active] ** 2))

    def force_vector(self, x: np.ndarray) -> np.ndarray:
        """Total force (3,) N that the probe exerts on the finger."""
        d, dist, pen, active = self._gaps(x)
        if not active.size:
            return np.zeros(3)
        n = d[active] / np.maximum(dist[active], 1e-9)[:, None]
        return (self.stiffness * pen[active, None] * n).sum(axis=0)

    def force(self, x: np.ndarray) -> float:
        """Magnitude of the total probe force (N)."""
        return float(np.linalg.norm(self.force_vector(x)))

    def penetration(self, x: np.ndarray) -> float:
        """Deepest penetration (mm) of a surface point into the probe (0 without contact)."""
        _, _, pen, active = self._gaps(x)
        return float(pen[active].max()) if active.size else 0.0

    def gradient_hessian(self, x: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
        """dE/dx (3p,) and the Gauss-Newton Hessian (3p, 3p)."""
        d, dist, pen, active = self._gaps(x)
        n_dof = 3 * self.W.shape[1]
        if not active.size:
            return np.zeros(n_dof), sp.csr_matrix((n_dof, n_dof))
        n = d[active] / np.maximum(dist[active], 1e-9)[:, None]
        Wa = self.W[active]
        Wk = sp.kron(Wa, sp.identity(3, format="csr"), format="csr")
        g_pts = -self.stiffness * pen[active, None] * n
        grad = Wk.T @ g_pts.ravel()
        blocks = self.stiffness * n[:, :, None] * n[:, None, :]
        H = Wk.T @ block_diagonal(blocks) @ Wk
        return grad, H.tocsr()


def SphereContact(W: sp.csr_matrix, centre: np.ndarray, radius: float, stiffness: float = 5.0) -> ProbeContact:
    """A spherical probe of ``radius`` at ``centre`` (3,): :class:`ProbeContact` with ``a == b``."""
    c = np.asarray(centre, dtype=float)
    return ProbeContact(W, c, c.copy(), float(radius), float(stiffness))
