"""Linear-algebra helpers of poe.arap: the sparse factorisation and Anderson acceleration."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.linalg as sla
import scipy.sparse.linalg as spla

__all__ = ["AndersonAccelerator", "FACTORIZATIONS", "factorize"]


class AndersonAccelerator:
    """Type-II Anderson acceleration of a fixed-point map ``x -> g(x)`` with ``m`` past steps."""

    def __init__(self, m: int):
        self.m = m
        self.dF = None
        self.dG = None
        self.reset()

    def reset(self) -> None:
        self.prev_f = None
        self.prev_g = None
        self.count = 0
        self.head = 0

    def step(self, x: np.ndarray, g: np.ndarray) -> np.ndarray | None:
        """Return the accelerated iterate, or None when there is no history yet."""
        f = g - x
        if self.dF is None:
            self.dF = np.empty((self.m, f.size))
            self.dG = np.empty((self.m, f.size))
            self.gram = np.empty((self.m, self.m))
        if self.prev_f is not None:
            h = self.head
            np.subtract(f, self.prev_f, out=self.dF[h])
            np.subtract(g, self.prev_g, out=self.dG[h])
            self.count = min(self.count + 1, self.m)
            # einsum, not BLAS: multi-threaded BLAS workers that spin after a call slow the
            # single-threaded rest of the iteration on small machines
            row = np.einsum("ij,j->i", self.dF[: self.count], self.dF[h])
            self.gram[h, : self.count] = row
            self.gram[: self.count, h] = row
            self.head = (h + 1) % self.m
        self.prev_f, self.prev_g = f, g
        k = self.count
        if k == 0:
            return None
        gram = self.gram[:k, :k]
        rhs = np.einsum("ij,j->i", self.dF[:k], f)
        reg = 1e-10 * max(float(np.trace(gram)) / k, np.finfo(float).tiny)
        try:
            theta = np.linalg.solve(gram + reg * np.eye(k), rhs)
        except np.linalg.LinAlgError:
            self.reset()
            return None
        if not np.all(np.isfinite(theta)):
            self.reset()
            return None
        return g - np.einsum("i,ij->j", theta, self.dG[:k])


FACTORIZATIONS = ("auto", "splu", "banded", "cholmod")

# "auto" picks the banded Cholesky when its solve touches fewer than this many band entries per
# nonzero of the sparse LU factors (measured here: LAPACK's banded solve costs about 3-4 ns per
# band entry and column, SuperLU's about 7 ns per factor nonzero), and its factorisation
# (about n * bandwidth^2 flops) stays small.
_BANDED_PER_LU_NNZ = 1.5
_BANDED_MAX_FLOPS = 3e7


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
        where its solve is cheaper than SuperLU's (small meshes), else SuperLU.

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
        try:
            from sksparse.cholmod import cholesky  # optional accelerator
        except ImportError:
            raise ImportError("factorization='cholmod' needs scikit-sparse (pip install scikit-sparse)") from None
        return cholesky(sp.csc_matrix(A)), "cholmod"
    m = A.shape[0]
    if m == 0:  # every vertex is a handle
        return (lambda b: np.empty((0,) + np.shape(b)[1:])), "none"
    coo = sp.coo_matrix(A)
    bandwidth = int(np.max(np.abs(coo.row - coo.col))) if coo.nnz else 0
    if kind == "banded" or (kind == "auto" and m * bandwidth ** 2 <= _BANDED_MAX_FLOPS):
        banded = _banded_cholesky(coo, m, bandwidth)
        if kind == "banded":
            return banded, "banded"
    try:
        lu = spla.splu(sp.csc_matrix(A), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
    except RuntimeError as exc:  # exactly singular
        raise ValueError(f"the free-vertex Laplacian is singular ({exc}); every part of the mesh needs a handle") from exc
    if kind == "auto" and m * bandwidth ** 2 <= _BANDED_MAX_FLOPS and \
            m * (bandwidth + 1) <= _BANDED_PER_LU_NNZ * (lu.L.nnz + lu.U.nnz):
        return banded, "banded"
    return lu.solve, "splu"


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
