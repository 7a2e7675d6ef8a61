"""Linear-algebra helpers of poe.arap: the sparse factorisation and Anderson acceleration."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from ._optional import require

__all__ = ["AndersonAccelerator", "FACTORIZATIONS", "factorize"]


class AndersonAccelerator:
    """Type-II Anderson acceleration of ``B`` independent fixed-point maps ``x -> g(x)`` (one per
    frame of a batch), each with its own history of up to ``m`` past steps.

    Frame ``b`` gets exactly what a single-frame accelerator fed only frame ``b``'s iterates would
    give: its own ring buffer, Gram matrix, regularisation and resets (``B = 1`` is the plain case).

    Parameters
    ----------
    m : int
        History length (``>= 1``).
    B : int
        Number of frames.
    size : int
        Length of one frame's vector.
    """

    def __init__(self, m: int, B: int, size: int):
        self.m, self.B, self.size = int(m), int(B), int(size)
        self.dF = np.zeros((B, m, size))
        self.dG = np.zeros((B, m, size))
        self.gram = np.zeros((B, m, m))
        self.prev_f = np.zeros((B, size))
        self.prev_g = np.zeros((B, size))
        self.has_prev = np.zeros(B, dtype=bool)
        self.count = np.zeros(B, dtype=np.int64)
        self.head = np.zeros(B, dtype=np.int64)
        self.uniform = True

    def reset(self, frames=None) -> None:
        """Forget the history of ``frames`` (a boolean mask or indices; all when None)."""
        if frames is None or np.size(frames) == self.B and np.asarray(frames).dtype == bool and np.all(frames):
            self.has_prev[:] = False
            self.count[:] = 0
            self.head[:] = 0
            self.uniform = True  # every frame at the same point of its history
            return
        self.has_prev[frames] = False
        self.count[frames] = 0
        self.head[frames] = 0
        self.uniform = False

    def keep(self, frames: np.ndarray) -> None:
        """Keep only the frames ``frames (B,) bool`` (the others have finished)."""
        for name in ("dF", "dG", "gram", "prev_f", "prev_g", "has_prev", "count", "head"):
            setattr(self, name, getattr(self, name)[frames])
        self.B = int(np.count_nonzero(frames))

    def step(self, x: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Accelerated iterates ``(B, size)`` from ``x`` and ``g = g(x)`` (both ``(B, size)``), and
        which frames have one (``(B,) bool``; false where there is no history yet or the
        least-squares system failed; those rows of the first array are meaningless)."""
        f = g - x
        if self.uniform:  # the same ring slots in use for every frame (always so for B = 1)
            return self._step_uniform(f, g)
        m = self.m
        upd = np.flatnonzero(self.has_prev)
        if upd.size:
            h = self.head[upd]
            self.dF[upd, h] = f[upd] - self.prev_f[upd]
            self.dG[upd, h] = g[upd] - self.prev_g[upd]
            self.count[upd] = np.minimum(self.count[upd] + 1, m)
            row = np.einsum("bij,bj->bi", self.dF[upd], self.dF[upd, h])
            self.gram[upd, h, :] = row
            self.gram[upd, :, h] = row
            self.head[upd] = (h + 1) % m
        self.prev_f, self.prev_g = f, g  # rebound, never written into (see _step_uniform)
        self.has_prev[...] = True
        k = self.count
        ok = k > 0
        if not ok.any():
            return g, ok
        valid = np.arange(m)[None, :] < k[:, None]  # ring slots in use, (B, m)
        pair = valid[:, :, None] & valid[:, None, :]
        A = np.where(pair, self.gram, 0.0)
        reg = 1e-10 * np.maximum(np.einsum("bii->b", A) / np.maximum(k, 1), np.finfo(float).tiny)
        A[:, np.arange(m), np.arange(m)] += np.where(valid, reg[:, None], 1.0)  # unused slots: theta 0
        rhs = np.where(valid, np.einsum("bij,bj->bi", self.dF, f), 0.0)
        return self._combine(A, rhs, self.dG, g, ok)

    def _step_uniform(self, f, g):
        m, h, k = self.m, int(self.head[0]), int(self.count[0])
        if self.has_prev[0]:
            np.subtract(f, self.prev_f, out=self.dF[:, h])
            np.subtract(g, self.prev_g, out=self.dG[:, h])
            k = min(k + 1, m)
            # einsum, not BLAS: multi-threaded BLAS workers that spin after a call slow the
            # single-threaded rest of the iteration on small machines
            row = np.einsum("bij,bj->bi", self.dF[:, :k], self.dF[:, h])
            self.gram[:, h, :k] = row
            self.gram[:, :k, h] = row
            self.count[:], self.head[:] = k, (h + 1) % m
        # f is a fresh array; g is kept by reference (the prev arrays are only ever rebound,
        # never written into, and the caller does not modify g afterwards)
        self.prev_f, self.prev_g = f, g
        self.has_prev[:] = True
        if k == 0:
            return g, np.zeros(self.B, dtype=bool)
        A = self.gram[:, :k, :k].copy()
        reg = 1e-10 * np.maximum(np.einsum("bii->b", A) / k, np.finfo(float).tiny)
        A[:, np.arange(k), np.arange(k)] += reg[:, None]
        rhs = np.einsum("bij,bj->bi", self.dF[:, :k], f)
        return self._combine(A, rhs, self.dG[:, :k], g, np.ones(self.B, dtype=bool))

    def _combine(self, A, rhs, dG, g, ok):
        """Solve the frames' least-squares systems; ``g - theta dG`` where they succeed."""
        try:
            theta = np.linalg.solve(A, rhs[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            self.reset()
            return g, np.zeros(self.B, dtype=bool)
        finite = np.isfinite(theta).all(axis=1)
        if not finite.all():
            self.reset(~finite)
            ok = ok & finite
            theta[~finite] = 0.0
        return g - np.einsum("bi,bij->bj", theta, dG), ok


FACTORIZATIONS = ("auto", "splu", "banded", "cholmod")

# "auto" picks the banded Cholesky only for a very narrow band (bandwidth after reverse
# Cuthill-McKee below this), else SuperLU. Measured here (2026-12-16, 2 shared cores): SuperLU's
# solve with 3 right-hand sides took 0.06 ms against the banded 0.23 ms on a 642-vertex
# icosphere (bandwidth 48), 0.54 ms against 1.0 ms on the 2k finger envelope (bandwidth 61); and
# LAPACK's blocked banded factorisation (bandwidth >= 32) calls multi-threaded level-3 BLAS, which
# on the loaded machine took 2.7 s instead of 11 ms (one thread) for a 2k capsule (bandwidth 70).
_BANDED_MAX_BANDWIDTH = 16
def factorize(A: sp.spmatrix, kind: str = "auto"):
    """Factorise the SPD matrix ``A`` once; return ``(solve, name)``.

    Parameters
    ----------
    A : (m, m) sparse, symmetric positive definite
        Best given in a bandwidth-reducing order (the solver passes its free vertices in reverse
        Cuthill-McKee order).
    kind : {"auto", "splu", "banded", "cholmod"}
        ``"splu"``: scipy's SuperLU (minimum-degree ordering on ``A + A^T``, symmetric mode, no
        pivoting); ``"banded"``: LAPACK's banded Cholesky (``scipy.linalg.cholesky_banded``) in the
        given order; ``"cholmod"``: CHOLMOD from the optional scikit-sparse; ``"auto"``: banded
        for a bandwidth below 16, else SuperLU (see ``_BANDED_MAX_BANDWIDTH``).

    Returns
    -------
    solve : callable
        ``solve(b)`` for ``b (m,)`` or ``(m, k)``.
    name : str
        The factorisation used (``"none"`` for an empty matrix).
    """
    if kind not in FACTORIZATIONS:
        raise ValueError(f"factorization: expected one of {FACTORIZATIONS}, got {kind!r}")
    if kind == "cholmod":
        cholmod = require("sksparse.cholmod", "scikit-sparse", "factorization='cholmod'")
        return cholmod.cholesky(sp.csc_matrix(A)), "cholmod"
    m = A.shape[0]
    if m == 0:  # every vertex is a handle
        return (lambda b: np.empty((0,) + np.shape(b)[1:])), "none"
    coo = sp.coo_matrix(A)
    bandwidth = int(np.max(np.abs(coo.row - coo.col))) if coo.nnz else 0
    if kind == "banded" or (kind == "auto" and bandwidth < _BANDED_MAX_BANDWIDTH):
        return _banded_cholesky(coo, m, bandwidth), "banded"
    try:
        lu = spla.splu(sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
    except RuntimeError as exc:  # exactly singular
        raise ValueError(f"the free-vertex Laplacian is singular ({exc}); every part of the mesh needs a handle") from exc
    return _chunked(lu.solve), "splu"


# SuperLU solves more than about ten right-hand sides at once with level-3 BLAS, which calls
# OpenBLAS's threads: measured here (2026-12-16, 2 shared cores, the 2k finger envelope) 1,283 us per
# column for 12 columns against 56 us for 9 (50 us with one BLAS thread). Blocks of 9 columns keep
# to the single-threaded path whatever the thread settings.
_SOLVE_COLUMNS = 9


def _chunked(solve):
    """``solve(b)`` for ``b (m, k)``, in blocks of at most ``_SOLVE_COLUMNS`` columns."""

    def solve_blocks(b):
        if b.ndim == 1 or b.shape[1] <= _SOLVE_COLUMNS:
            return solve(b)
        out = np.empty(b.shape)
        for j in range(0, b.shape[1], _SOLVE_COLUMNS):
            out[:, j:j + _SOLVE_COLUMNS] = solve(b[:, j:j + _SOLVE_COLUMNS])
        return out

    return solve_blocks


def _banded_cholesky(coo: sp.coo_matrix, m: int, bandwidth: int):
    """Banded Cholesky of an SPD matrix given as COO; returns ``solve(b)``."""
    lower = coo.row >= coo.col
    ab = np.zeros((bandwidth + 1, m))
    np.add.at(ab, (coo.row[lower] - coo.col[lower], coo.col[lower]), coo.data[lower])
    try:
        c = sla.cholesky_banded(ab, lower=True, check_finite=False)
    except np.linalg.LinAlgError as exc:
        raise ValueError(f"the free-vertex Laplacian is singular ({exc}); every part of the mesh needs a handle") from exc

    def solve(b):
        return sla.cho_solve_banded((c, True), b, check_finite=False)

    return solve
