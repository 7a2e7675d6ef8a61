"""Linear-algebra helpers of poe.arap: the sparse factorisation and Anderson acceleration."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["AndersonAccelerator", "factorize"]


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


def factorize(A: sp.csc_matrix, kind: str):
    """Return ``(solve, name)`` for the SPD matrix ``A``; ``solve`` takes an ``(n, 3)`` array."""
    if kind not in ("splu", "cholmod"):
        raise ValueError(f"factorization: expected 'splu' or 'cholmod', got {kind!r}")
    if kind == "cholmod":
        try:
            from sksparse.cholmod import cholesky  # optional accelerator
        except ImportError:
            raise ImportError("factorization='cholmod' needs scikit-sparse (pip install scikit-sparse)") from None
        return cholesky(A), "cholmod"
    try:
        lu = spla.splu(A, permc_spec="COLAMD", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError as exc:  # exactly singular
        raise ValueError(f"the free-vertex Laplacian is singular ({exc}); every part of the mesh needs a handle") from exc
    return lu.solve, "splu"
