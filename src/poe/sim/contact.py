"""Penalty contact between a rigid spherical probe and embedded surface points.

Energy ``k/2 * sum_i max(0, R - |p_i - c|)^2`` over the embedded outer-surface points ``p_i``;
the Hessian keeps the (positive semi-definite) normal part ``k n n^T`` (Gauss-Newton).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .tendons import block_diagonal

__all__ = ["SphereContact", "probe_centre"]


def probe_centre(surface_point: np.ndarray, inward_direction: np.ndarray, radius: float, depth: float) -> np.ndarray:
    """Centre (3,) of a sphere of ``radius`` pushed ``depth`` mm past ``surface_point`` along ``inward_direction``."""
    n = np.asarray(inward_direction, dtype=float)
    n = n / np.linalg.norm(n)
    return np.asarray(surface_point, dtype=float) + n * (depth - radius)


@dataclass
class SphereContact:
    """A rigid sphere pushing embedded surface points.

    Attributes
    ----------
    W : (k, p) csr_matrix
        Embedding of the contact-capable surface points in the FEM nodes.
    centre : (3,) float
    radius : float
        mm.
    stiffness : float
        Penalty stiffness per point, N/mm.
    """

    W: sp.csr_matrix
    centre: np.ndarray
    radius: float
    stiffness: float = 5.0

    def _gaps(self, x: np.ndarray):
        p = self.W @ x
        d = p - self.centre
        dist = np.linalg.norm(d, axis=1)
        pen = self.radius - dist
        active = np.flatnonzero(pen > 0)
        return d, dist, pen, active

    def energy(self, x: np.ndarray) -> float:
        _, _, pen, active = self._gaps(x)
        return float(0.5 * self.stiffness * np.sum(pen[active] ** 2))

    def force(self, x: np.ndarray) -> float:
        """Magnitude of the total probe force (N)."""
        d, dist, pen, active = self._gaps(x)
        if not active.size:
            return 0.0
        n = d[active] / np.maximum(dist[active], 1e-9)[:, None]
        return float(np.linalg.norm((self.stiffness * pen[active, None] * n).sum(axis=0)))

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
