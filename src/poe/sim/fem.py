"""Compressible neo-Hookean P1 tetrahedra: energy, internal forces and (PSD-projected) stiffness.

Energy density (Simo/Bonet form) with Lamé parameters ``mu``, ``lam``::

    W(F) = mu/2 (tr(F^T F) - 3) - mu ln J + lam/2 (ln J)^2,    J = det F

Units: mm, N, MPa (N/mm^2). The exact tangent gives Newton's quadratic convergence; optionally the element
tangents are projected onto positive semi-definite matrices (negative eigenvalues of the
9 x 9 tangent clamped to zero), which the equilibrium solver falls back to when a step fails.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["lame_parameters", "ElasticBody"]


def lame_parameters(youngs_modulus, poisson_ratio: float):
    """(mu, lam) in MPa from Young's modulus (MPa; a float or (q,) per element) and Poisson's ratio."""
    if not np.all(np.asarray(youngs_modulus) > 0):
        raise ValueError(f"youngs_modulus must be > 0, got {youngs_modulus}")
    if not 0 <= poisson_ratio < 0.5:
        raise ValueError(f"poisson_ratio must be in [0, 0.5), got {poisson_ratio}")
    mu = youngs_modulus / (2 * (1 + poisson_ratio))
    lam = youngs_modulus * poisson_ratio / ((1 + poisson_ratio) * (1 - 2 * poisson_ratio))
    return mu, lam


def _per_element(value, ndim: int):
    """A float as it is; a (q,) array shaped (q, 1, ..., 1) with ``ndim`` trailing axes to broadcast."""
    return value if np.ndim(value) == 0 else np.reshape(value, (-1,) + (1,) * ndim)


class ElasticBody:
    """A neo-Hookean solid discretised with linear tetrahedra.

    Parameters
    ----------
    nodes : (p, 3) float
        Rest node positions (mm).
    tets : (q, 4) int
        Positively oriented tetrahedra.
    youngs_modulus : float or (q,) float
        MPa (Dragon Skin 20: about 0.3-0.6); an array gives each element its own.
    poisson_ratio : float
    """

    def __init__(self, nodes: np.ndarray, tets: np.ndarray, youngs_modulus: float, poisson_ratio: float):
        nodes = np.asarray(nodes, dtype=np.float64)
        tets = np.asarray(tets, dtype=np.int64)
        if nodes.ndim != 2 or nodes.shape[1] != 3:
            raise ValueError(f"nodes: expected shape (p, 3), got {nodes.shape}")
        if tets.ndim != 2 or tets.shape[1] != 4:
            raise ValueError(f"tets: expected shape (q, 4), got {tets.shape}")
        self.nodes = nodes
        self.tets = tets
        if np.ndim(youngs_modulus) not in (0, 1) or (np.ndim(youngs_modulus) == 1 and len(youngs_modulus) != len(tets)):
            raise ValueError(f"youngs_modulus: expected a float or shape ({len(tets)},), got shape {np.shape(youngs_modulus)}")
        self.mu, self.lam = lame_parameters(youngs_modulus, poisson_ratio)
        X = nodes[tets]                                   # (q, 4, 3)
        Dm = np.transpose(X[:, 1:] - X[:, :1], (0, 2, 1))  # (q, 3, 3) columns = edges
        self.volumes = np.linalg.det(Dm) / 6.0
        if np.any(self.volumes <= 0):
            raise ValueError(f"tets: {int((self.volumes <= 0).sum())} tetrahedra are inverted or degenerate")
        Dm_inv = np.linalg.inv(Dm)                        # (q, 3, 3)
        # Shape-function gradients G[q, a, j] = dN_a/dX_j.
        G = np.zeros((len(tets), 4, 3))
        G[:, 1:, :] = Dm_inv
        G[:, 0, :] = -Dm_inv.sum(axis=1)
        self.shape_gradients = G
        # B[q, (i, j), (a, k)] = delta_ik G[q, a, j]: dF/dx as a (9, 12) matrix per element.
        B = np.zeros((len(tets), 3, 3, 4, 3))
        for i in range(3):
            B[:, i, :, :, i] = np.transpose(G, (0, 2, 1))
        self._B = B.reshape(len(tets), 9, 12)
        self._BT_vol = np.transpose(self._B, (0, 2, 1)) * self.volumes[:, None, None]
        self._build_pattern()
        self._last_F: tuple | None = None  # (x bytes, (dtype, shape), F, J) of the last x

    @property
    def n_nodes(self) -> int:
        return len(self.nodes)

    def _build_pattern(self) -> None:
        dof = (3 * self.tets[:, :, None] + np.arange(3)).reshape(-1, 12)  # (q, 12)
        rows = np.repeat(dof, 12, axis=1).ravel()
        cols = np.tile(dof, (1, 12)).ravel()
        n = 3 * self.n_nodes
        keys = rows * n + cols
        uniq, inverse = np.unique(keys, return_inverse=True)
        self._coo_to_csr = inverse
        self._csr_rows = uniq // n
        self._csr_cols = uniq % n
        indptr = np.zeros(n + 1, dtype=np.int64)
        np.add.at(indptr, self._csr_rows + 1, 1)
        self._indptr = np.cumsum(indptr)
        self._nnz = len(uniq)
        self._dof = dof

    def deformation_gradients(self, x: np.ndarray) -> np.ndarray:
        """F (q, 3, 3) for deformed node positions ``x`` (p, 3)."""
        return np.einsum("qai,qaj->qij", x[self.tets], self.shape_gradients)

    def _gradients_and_jacobians(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``F`` (q, 3, 3) and ``J = det F`` (q,) of ``x``, remembered for the last ``x`` (bit for bit):
        the equilibrium solver asks for them three times at each accepted point (the line search's
        mesh check and energy, then the next Newton step's forces). Read-only results."""
        x = np.asarray(x)
        key = x.tobytes()
        if self._last_F is not None and self._last_F[0] == key and self._last_F[1] == (x.dtype, x.shape):
            return self._last_F[2], self._last_F[3]
        F = self.deformation_gradients(x)
        J = np.linalg.det(F)
        self._last_F = (key, (x.dtype, x.shape), F, J)
        return F, J

    def energy(self, x: np.ndarray) -> float:
        """Total strain energy (N mm); ``inf`` if any element is inverted."""
        F, J = self._gradients_and_jacobians(x)
        if np.any(J <= 0):
            return np.inf
        lnJ = np.log(J)
        W = 0.5 * self.mu * (np.einsum("qij,qij->q", F, F) - 3) - self.mu * lnJ + 0.5 * self.lam * lnJ**2
        return float(np.dot(self.volumes, W))

    def min_jacobian(self, x: np.ndarray) -> float:
        """Smallest det F over the elements (<= 0 means an inverted element)."""
        return float(self._gradients_and_jacobians(x)[1].min())

    def gradient_hessian(self, x: np.ndarray, hessian: bool = True,
                         project: bool = False) -> tuple[np.ndarray, sp.csr_matrix | None]:
        """Internal force vector and stiffness at ``x``.

        Returns
        -------
        gradient : (3p,) float64
            dE/dx flattened node-major (x0, y0, z0, x1, ...).
        hessian : (3p, 3p) csr_matrix or None
            Tangent stiffness; with ``project=True`` each element's 9 x 9 tangent is projected
            onto the PSD cone (robust far from equilibrium, but only linearly convergent).
        """
        F, J = self._gradients_and_jacobians(x)
        if np.any(J <= 0):
            raise ValueError(f"deformation: {int((J <= 0).sum())} inverted elements")
        Finv = np.linalg.inv(F)
        FinvT = np.transpose(Finv, (0, 2, 1))
        lnJ = np.log(J)
        mu, lam = self.mu, self.lam   # floats, or (q,) per element
        P = _per_element(mu, 2) * (F - FinvT) + (lam * lnJ)[:, None, None] * FinvT       # (q, 3, 3)
        G = self.shape_gradients
        f = self.volumes[:, None, None] * np.einsum("qij,qaj->qai", P, G)  # (q, 4, 3)
        grad = np.bincount(self._dof.ravel(), weights=f.ravel(), minlength=3 * self.n_nodes)
        if not hessian:
            return grad, None
        q = len(F)
        eye = np.eye(3)
        c = (mu - lam * lnJ)[:, None, None, None, None]
        # A[q, i, j, k, l] = dP_ij / dF_kl
        A = (_per_element(mu, 4) * np.einsum("ik,jl->ijkl", eye, eye)[None]
             + c * np.einsum("qjk,qli->qijkl", Finv, Finv)
             + _per_element(lam, 4) * np.einsum("qji,qlk->qijkl", Finv, Finv))
        A = A.reshape(q, 9, 9)
        A = 0.5 * (A + np.transpose(A, (0, 2, 1)))
        if project:
            w, V = np.linalg.eigh(A)
            if np.any(w < 0):
                A = np.einsum("qik,qk,qjk->qij", V, np.clip(w, 0.0, None), V)
        K = self._BT_vol @ A @ self._B
        data = np.bincount(self._coo_to_csr, weights=K.reshape(-1), minlength=self._nnz)
        n = 3 * self.n_nodes
        H = sp.csr_matrix((data, self._csr_cols, self._indptr), shape=(n, n))
        return grad, H
