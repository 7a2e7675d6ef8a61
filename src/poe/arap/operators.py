"""Sparse operators of the ARAP iteration, in a vertex order with the free vertices first.

:class:`ARAPOperators` renumbers the vertices so that the free ones come first and the handles
last (``perm[new] = old``), which makes every "free rows" selection a slice. The iteration keeps
one buffer ``X (4n, 3)``: rows ``[0, n)`` hold the positions ``P`` in the new order, rows
``[n, 4n)`` the rotations as ``Rmat[(b * n + l), a] = R_l[a, b]``. With it, one iteration is

* right-hand sides for every vertex, ``BR = B @ X[n:]`` with
  ``b_k = sum_j (w_kj / 2)(R_k + R_j)(p_k - p_j)``;
* the solve for the free rows;
* the local-step matrices of all cells in one product ``Mo = G @ X``: ``G = [K | I_3 (x) Q]`` gives
  ``S_k^T + sum_l Q_kl R_l`` laid out like ``Rmat``, where ``K @ P`` are the transposed covariances
  ``S_k^T = sum_j w_kj e'_kj e_kj^T`` (``e`` rest and ``e'`` deformed edge vectors).

Two identities keep the energy cheap: ``B = K^T / 2``, so ``sum_k <R_k, S_k^T> = 2 <P, B R>``, and
``|R_k|_F^2 = 3`` for rotations. (Measured here: this layout, three columns per product, ran
faster inside the iteration than per-edge products with nine columns, whose intermediate arrays
do not stay in cache.)
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["ARAPOperators"]


class ARAPOperators:
    """Permuted operators of one mesh and handle set.

    Parameters
    ----------
    V : (n, 3) float64
        Rest positions (original order).
    edges : (e, 2) int64
        Undirected edges (original numbering).
    weights : (e,) float64
        Their clamped cotangent weights.
    free_ids : (n - k,) int64
        The free vertices, in the order wanted for them.
    handle_ids : (k,) int64
    coupling : (2e,) float64 or None
        Rotation-coupling weights ``c_kl`` of the ordered edges ``(edges[:, 0], edges[:, 1])``
        followed by the reversed ones; None for no coupling (plain ARAP).
    lamA : float
        ``lam * area``.

    Attributes
    ----------
    perm, iperm : (n,) int64
        ``perm[new] = old``, ``iperm[old] = new``.
    nf : int
        Number of free vertices (rows ``[0, nf)`` in the new order).
    rest : (n, 3) float64
        Rest positions in the new order.
    B : (n, 3n) csr
        Right-hand-side operator acting on ``Rmat``.
    K : (3n, n) csr
        Transposed covariances acting on ``P``: ``(K @ P)[b * n + k, a] = S_k^T[a, b]``.
    G : (3n, 4n) csr
        ``[K | I_3 (x) Q]`` with ``Q = 2 lam A (C + diag(C 1))``, ``C_kl = c_kl``.
    adjacency : (n, n) csr
        Unweighted neighbour matrix (new order).
    """

    def __init__(self, V, edges, weights, free_ids, handle_ids, coupling, lamA):
        n = V.shape[0]
        free = np.asarray(free_ids, dtype=np.int64)
        self.perm = np.concatenate([free, np.asarray(handle_ids, dtype=np.int64)])
        self.iperm = np.empty(n, dtype=np.int64)
        self.iperm[self.perm] = np.arange(n)
        self.n, self.nf = n, len(free)
        self.rest = V[self.perm]
        ep = self.iperm[edges]
        src = np.concatenate([ep[:, 0], ep[:, 1]])
        dst = np.concatenate([ep[:, 1], ep[:, 0]])
        wd = np.concatenate([weights, weights])
        e = self.rest[src] - self.rest[dst]  # rest edge of cell src towards dst
        self.adjacency = sp.csr_matrix((np.ones(len(src)), (src, dst)), shape=(n, n))
        # K: (K @ P)[b * n + k, a] = sum_j w_kj (p_k - p_j)[a] e_kj[b]
        k_rows = np.concatenate([b * n + np.concatenate([src, src]) for b in range(3)])
        k_cols = np.tile(np.concatenate([src, dst]), 3)
        we = wd[:, None] * e
        k_vals = np.concatenate([np.concatenate([we[:, b], -we[:, b]]) for b in range(3)])
        self.K = sp.csr_matrix((k_vals, (k_rows, k_cols)), shape=(3 * n, n))
        # B: (B @ Rmat)[k, a] = sum_c sum_j (w_kj / 2)(R_k + R_j)[a, c] e_kj[c], which is K^T / 2
        self.B = (0.5 * self.K.T).tocsr()
        self.coupling_sum = 0.0
        # G = [K | I_3 (x) Q], assembled in one go
        if coupling is None or lamA == 0:
            self.G = sp.csr_matrix((k_vals, (k_rows, k_cols)), shape=(3 * n, 4 * n))
        else:
            d = np.bincount(src, weights=coupling, minlength=n)
            self.coupling_sum = float(d.sum())
            # Q = 2 lam A (C + diag(C 1)), C_kl = c_kl, repeated on the three diagonal blocks
            q_rows = np.concatenate([src, np.arange(n)])
            q_cols = np.concatenate([dst, np.arange(n)])
            q_vals = 2.0 * lamA * np.concatenate([coupling, d])
            rows = np.concatenate([k_rows] + [b * n + q_rows for b in range(3)])
            cols = np.concatenate([k_cols] + [(b + 1) * n + q_cols for b in range(3)])
            vals = np.concatenate([k_vals, q_vals, q_vals, q_vals])
            self.G = sp.csr_matrix((vals, (rows, cols)), shape=(3 * n, 4 * n))

    def compat_G(self, lamA: float, valence: np.ndarray) -> sp.csr_matrix:
        """Open3D's local-step operator ``[2 K | I_3 (x) Qc]``, ``Qc = diag(4 lam A / |N(k)|) A``
        (``valence`` in the original order; a vertex on no edge gets no coupling)."""
        val = valence[self.perm]
        scale = np.divide(4.0 * lamA, val, out=np.zeros(self.n), where=val > 0)
        Qc = (sp.diags(scale) @ self.adjacency).tocsr()
        return sp.hstack([2.0 * self.K, sp.block_diag([Qc, Qc, Qc])], format="csr")

    def new_buffer(self, B: int = 1) -> np.ndarray:
        """Work array ``X (4n, 3B)``: positions (new order), then the rotations (``Rmat``), zero;
        column ``3 f + a`` is coordinate ``a`` of frame ``f``."""
        return np.zeros((4 * self.n, 3 * B))

    def rotations_view(self, X: np.ndarray) -> np.ndarray:
        """View ``R[a, b, l]`` (``(3, 3, n)``) of the rotation rows of the buffer ``X (4n, 3)``; for
        ``B > 1`` frames, ``X (4n, 3B)``, the view ``R[a, b, f, l]`` (``(3, 3, B, n)``)."""
        return self.local_view(X[self.n:])

    def local_view(self, Mo: np.ndarray) -> np.ndarray:
        """View of a ``(3n, 3B)`` product laid out like ``Rmat``: ``(3, 3, n)`` for ``B = 1``, else
        ``(3, 3, B, n)``."""
        B = Mo.shape[1] // 3
        v = Mo.reshape(3, self.n, B, 3).transpose(3, 0, 2, 1)
        return v[:, :, 0] if B == 1 else v
