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

__all__ = ["ARAPOperators", "OperatorPattern", "sparse_times_dense", "sparse_times_rows"]

try:  # scipy's own kernels behind csr @ dense: called directly, they skip scipy's per-call checks
    from scipy.sparse._sparsetools import csr_matvec as _csr_matvec
    from scipy.sparse._sparsetools import csr_matvecs as _csr_matvecs
except ImportError:  # pragma: no cover - another scipy layout: the public operator
    _csr_matvec = _csr_matvecs = None


def sparse_times_dense(A: sp.csr_matrix, X: np.ndarray) -> np.ndarray:
    """``A @ X`` for a csr ``A (m, k)`` and a dense ``X (k, c)``, the same bits as ``A @ X``.

    For C-contiguous float64 ``X`` and float64 ``A`` it calls scipy's ``csr_matvecs`` (the kernel
    ``A @ X`` ends in) without the Python layer around it, which at 642 vertices cost about half
    as much again as the product itself (cProfile of a 50-iteration solve: 1.2 s of dispatch
    around 2.2 s of ``csr_matvecs``); anything else goes through ``A @ X``.
    """
    if (_csr_matvecs is None or X.ndim != 2 or X.dtype != np.float64 or A.dtype != np.float64
            or not X.flags.c_contiguous):
        return A @ X
    m, k = A.shape
    if X.shape[0] != k:
        raise ValueError(f"X: expected {k} rows, got {X.shape}")
    Y = np.zeros((m, X.shape[1]))
    _csr_matvecs(m, k, X.shape[1], A.indptr, A.indices, A.data, X.ravel(), Y.ravel())
    return Y


def sparse_times_rows(A: sp.csr_matrix, XT: np.ndarray) -> np.ndarray:
    """``(A @ XT.T).T`` for a csr ``A (m, k)`` and ``XT (c, k)`` whose rows are C-contiguous:
    ``(c, m)``, the same bits as ``A @ XT.T``.

    One ``csr_matvec`` per row (each product sums a row's entries in the same order as the
    multi-column kernel); measured here, three of them took 0.6-0.7x the time of one 3-column
    ``csr_matvecs`` (642 and 2.5k vertices).
    """
    m, k = A.shape
    if (_csr_matvec is None or XT.ndim != 2 or XT.dtype != np.float64 or A.dtype != np.float64
            or XT.strides[1] != 8):
        return np.ascontiguousarray((A @ XT.T).T)
    if XT.shape[1] != k:
        raise ValueError(f"XT: expected {k} columns, got {XT.shape}")
    Y = np.zeros((XT.shape[0], m))
    for a in range(XT.shape[0]):
        _csr_matvec(m, k, A.indptr, A.indices, A.data, XT[a], Y[a])
    return Y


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
    pattern : :class:`OperatorPattern`
        The sparsity structure they share.
    """

    def __init__(self, V, edges, weights, free_ids, handle_ids, coupling, lamA, *, defer: bool = False):
        # defer=True: only the order and the pattern now (enough for laplacian_blocks); the
        # operators when build() is called (the solver factorises in between)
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
        self._dst = dst
        wd = np.concatenate([weights, weights])
        # every operator has the pattern of "neighbours and the vertex itself" (per vertex row)
        pat = OperatorPattern(n, src, dst)
        self.pattern = pat
        self._args = (wd, coupling, lamA)
        self._adjacency = None
        if not defer:
            self.build()

    def build(self) -> None:
        """The operators ``K``, ``B``, ``G`` (done by the constructor unless ``defer``)."""
        wd, coupling, lamA = self._args
        pat, n, src, dst = self.pattern, self.n, self.pattern.src, self._dst
        e = self.rest[src] - self.rest[dst]  # rest edge of cell src towards dst
        we = wd[:, None] * e
        # K: (K @ P)[b * n + k, a] = sum_j w_kj (p_k - p_j)[a] e_kj[b]; block b has the pattern's
        # structure: off-diagonal -w_kj e_kj[b], diagonal sum_j w_kj e_kj[b]
        k_blocks = [pat.values(-we[:, b], np.bincount(src, weights=we[:, b], minlength=n)) for b in range(3)]
        self.K = pat.stacked(k_blocks)
        self._k_blocks = k_blocks
        # B: (B @ Rmat)[k, a] = sum_c sum_j (w_kj / 2)(R_k + R_j)[a, c] e_kj[c], which is K^T / 2
        self.B = pat.transposed_side_by_side([0.5 * v for v in k_blocks])
        self.coupling_sum = 0.0
        # G = [K | I_3 (x) Q], Q = 2 lam A (C + diag(C 1)), C_kl = c_kl (the pattern again)
        if coupling is None or lamA == 0:
            self.G = sp.csr_matrix((self.K.data, self.K.indices, self.K.indptr), shape=(3 * n, 4 * n))
        else:
            d = np.bincount(src, weights=coupling, minlength=n)
            self.coupling_sum = float(d.sum())
            q_vals = pat.values(2.0 * lamA * coupling, 2.0 * lamA * d)
            self.G = pat.with_coupling(k_blocks, q_vals)
        self._args = None

    @property
    def adjacency(self) -> sp.csr_matrix:
        """``(n, n)`` csr unweighted neighbour matrix (new order; built on first use)."""
        if self._adjacency is None:
            self._adjacency = self.pattern.matrix(np.where(self.pattern.rows == self.pattern.cols, 0.0, 1.0))
            self._adjacency.eliminate_zeros()
        return self._adjacency

    def laplacian_blocks(self, weights: np.ndarray) -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
        """Blocks ``L_ff, L_fh, L_hh`` (csr) of the Laplacian of the undirected edge ``weights``
        (the edges given to the constructor) in the new vertex order: free x free, free x
        constrained, constrained x constrained."""
        pat, nf = self.pattern, self.nf
        wd = np.concatenate([weights, weights])
        vals = pat.values(-wd, np.bincount(pat.src, weights=wd, minlength=self.n))
        return (pat.block(vals, 0, nf, 0, nf), pat.block(vals, 0, nf, nf, self.n),
                pat.block(vals, nf, self.n, nf, self.n))

    def compat_G(self, lamA: float, valence: np.ndarray) -> sp.csr_matrix:
        """Open3D's local-step operator ``[2 K | I_3 (x) Qc]``, ``Qc = diag(4 lam A / |N(k)|) A``
        (``valence`` in the original order; a vertex on no edge gets no coupling)."""
        val = valence[self.perm]
        scale = np.divide(4.0 * lamA, val, out=np.zeros(self.n), where=val > 0)
        pat = self.pattern
        qc = np.where(pat.rows == pat.cols, 0.0, scale[pat.rows])
        return pat.with_coupling([2.0 * v for v in self._k_blocks], qc)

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


class OperatorPattern:
    """CSR structure of "every vertex and its neighbours" (columns sorted in each row), which every
    operator here has: assembling them from it needs no COO conversion and no duplicate summing.

    Parameters
    ----------
    n : int
    src, dst : (2e,) int64
        Ordered edges (each undirected edge in both directions, no repeats, no self-loops).

    Attributes
    ----------
    rows, cols : (2e + n,) int64
        Entry ``t`` of the structure (row-major, sorted).
    indptr : (n + 1,) int64
    order : (2e + n,) int64
        Entry ``t`` holds item ``order[t]`` of ``[ordered edges..., diagonal 0..n-1]``.
    transpose : (2e + n,) int64
        Index of the entry ``(cols[t], rows[t])``.
    """

    def __init__(self, n: int, src: np.ndarray, dst: np.ndarray):
        self.n, self.src = n, src
        rows = np.concatenate([src, np.arange(n)])
        cols = np.concatenate([dst, np.arange(n)])
        key = rows * n + cols
        self.order = np.argsort(key, kind="stable")
        key = key[self.order]
        self.rows, self.cols = rows[self.order], cols[self.order]
        self.nnz = len(key)
        self.indptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(self.rows, minlength=n), out=self.indptr[1:])
        self.transpose = np.searchsorted(key, self.cols * n + self.rows)
        # the operators' index arrays are made in scipy's own index type (int32 when it fits):
        # given int64, csr_matrix scans and converts them (119 against 35 us at 27k entries)
        self.index_dtype = np.int32 if 6 * self.nnz + 4 * n < np.iinfo(np.int32).max else np.int64
        self._cols_idx = self.cols.astype(self.index_dtype)

    def values(self, off: np.ndarray, diag: np.ndarray) -> np.ndarray:
        """Entry values ``(nnz,)`` from per-ordered-edge values ``off (2e,)`` and ``diag (n,)``."""
        return np.concatenate([off, diag])[self.order]

    def matrix(self, vals: np.ndarray) -> sp.csr_matrix:
        """``(n, n)`` csr with this structure and the entry values ``vals``."""
        return sp.csr_matrix((vals, self.cols, self.indptr), shape=(self.n, self.n))

    def block(self, vals: np.ndarray, r0: int, r1: int, c0: int, c1: int) -> sp.csr_matrix:
        """The ``[r0, r1) x [c0, c1)`` block of :meth:`matrix` ``(vals)`` as csr."""
        r, c = self.rows, self.cols
        sel = (r >= r0) & (r < r1) & (c >= c0) & (c < c1)
        indptr = np.zeros(r1 - r0 + 1, dtype=self.index_dtype)
        np.cumsum(np.bincount(r[sel] - r0, minlength=r1 - r0), out=indptr[1:])
        return sp.csr_matrix((vals[sel], self._cols_idx[sel] - c0, indptr), shape=(r1 - r0, c1 - c0))

    def stacked(self, blocks: list) -> sp.csr_matrix:
        """``(3n, n)`` csr: the three blocks (entry values each) one above the other."""
        n, nnz = self.n, self.nnz
        indptr = np.concatenate([self.indptr[:-1] + b * nnz for b in range(3)] + [[3 * nnz]]).astype(self.index_dtype)
        return sp.csr_matrix((np.concatenate(blocks), np.tile(self._cols_idx, 3), indptr), shape=(3 * n, n))

    def transposed_side_by_side(self, blocks: list) -> sp.csr_matrix:
        """``(n, 3n)`` csr ``[A_0^T | A_1^T | A_2^T]`` of the three blocks (entry values each)."""
        n, nnz = self.n, self.nnz
        r = self.rows
        rowlen = np.diff(self.indptr)[r]
        within = np.arange(nnz) - self.indptr[r]
        data, indices = np.empty(3 * nnz), np.empty(3 * nnz, dtype=self.index_dtype)
        for b, vals in enumerate(blocks):
            pos = 3 * self.indptr[r] + b * rowlen + within
            data[pos] = vals[self.transpose]
            indices[pos] = b * n + self.cols
        return sp.csr_matrix((data, indices, (3 * self.indptr).astype(self.index_dtype)), shape=(n, 3 * n))

    def with_coupling(self, k_blocks: list, q_vals: np.ndarray) -> sp.csr_matrix:
        """``(3n, 4n)`` csr ``[K | I_3 (x) Q]`` from the three blocks of ``K`` and ``Q``'s values."""
        n, nnz = self.n, self.nnz
        t = np.arange(nnz)
        pos_k, pos_q = self.indptr[self.rows] + t, self.indptr[self.rows + 1] + t
        data, indices = np.empty(6 * nnz), np.empty(6 * nnz, dtype=self.index_dtype)
        for b, vals in enumerate(k_blocks):
            off = 2 * b * nnz
            data[off + pos_k], indices[off + pos_k] = vals, self.cols
            data[off + pos_q], indices[off + pos_q] = q_vals, (b + 1) * n + self.cols
        indptr = np.concatenate([2 * self.indptr[:-1] + 2 * b * nnz for b in range(3)] + [[6 * nnz]])
        return sp.csr_matrix((data, indices, indptr.astype(self.index_dtype)), shape=(3 * n, 4 * n))
