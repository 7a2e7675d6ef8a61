"""Linear-algebra helpers of poe.arap: the sparse factorisation, Anderson acceleration and the
pin of the BLAS threads."""

from __future__ import annotations

import threading

import numpy as np
import scipy.sparse as sp
import scipy.linalg as sla
from scipy.linalg.lapack import dgesv as _dgesv
import scipy.sparse.linalg as spla

from ._optional import require

__all__ = ["AndersonAccelerator", "FACTORIZATIONS", "factorize", "one_blas_thread"]

_TINY = float(np.finfo(np.float64).tiny)  # once: np.finfo per Anderson step cost ~50 us (small meshes)


class AndersonAccelerator:
    """Type-II Anderson acceleration of ``B`` independent fixed-point maps ``x -> g(x)`` (one per
    frame of a batch), each with its own history of up to ``m`` past steps.

    Frame ``b`` gets exactly, bit for bit, what a single-frame accelerator fed only frame ``b``'s
    iterates gives: while every frame is at the same point of its history (the same ring slot and
    count) all frames run one vectorised step; once the frames differ (a reset of some of them),
    each frame runs the single-frame step on its own row. A frame's used ring slots are always
    ``[0, count)``: a reset restarts it at slot 0.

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
        self._check_uniform()

    def keep(self, frames: np.ndarray) -> None:
        """Keep only the frames ``frames (B,) bool`` (the others have finished)."""
        for name in ("dF", "dG", "gram", "prev_f", "prev_g", "has_prev", "count", "head"):
            setattr(self, name, getattr(self, name)[frames])
        self.B = int(np.count_nonzero(frames))
        self._check_uniform()

    def _check_uniform(self) -> None:
        self.uniform = bool(self.B <= 1 or ((self.count == self.count[0]).all() and (self.head == self.head[0]).all()
                                            and (self.has_prev == self.has_prev[0]).all()))

    def step(self, x: np.ndarray, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Accelerated iterates ``(B, size)`` from ``x`` and ``g = g(x)`` (both ``(B, size)``), and
        which frames have one (``(B,) bool``; false where there is no history yet or the
        least-squares system failed; those rows of the first array are meaningless)."""
        f = g - x
        # the same ring slots in use for every frame (always so for B = 1): one vectorised step
        groups = [slice(None)] if self.uniform else [slice(b, b + 1) for b in range(self.B)]
        ks = [self._record(sl, f, g) for sl in groups]
        # f is a fresh array; g is kept by reference (the prev arrays are only ever rebound,
        # never written into, and the caller does not modify g afterwards)
        self.prev_f, self.prev_g = f, g
        self.has_prev[:] = True
        parts = [self._extrapolate(sl, k, f, g) for sl, k in zip(groups, ks)]
        self._check_uniform()
        if len(parts) == 1:
            return parts[0]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def step_single(self, x: np.ndarray, g: np.ndarray) -> np.ndarray | None:
        """:meth:`step` for one frame (``B = 1``), ``x`` and ``g`` of shape ``(size,)``: the same
        operations, without the per-frame bookkeeping. Returns the accelerated iterate
        ``(size,)``, or None where :meth:`step` says there is none."""
        f = g - x
        m, h, k = self.m, int(self.head[0]), int(self.count[0])
        dF, dG, gram = self.dF[0], self.dG[0], self.gram[0]
        if self.has_prev[0]:
            np.subtract(f, self.prev_f[0], out=dF[h])
            np.subtract(g, self.prev_g[0], out=dG[h])
            k = min(k + 1, m)
            row = np.matmul(dF[:k], dF[h])  # the bits of _rows_dot on the stack of one
            gram[h, :k] = row
            gram[:k, h] = row
            self.count[0], self.head[0] = k, (h + 1) % m
        self.prev_f, self.prev_g = f[None], g[None]
        self.has_prev[0] = True
        if k == 0:
            return None
        theta = _regularised_solve(gram[:k, :k].copy(), np.matmul(dF[:k], f))
        if theta is None:
            self.reset()
            return None
        return g - np.matmul(theta, dG[:k])

    def _record(self, sl: slice, f, g) -> int:
        """Put the newest differences of the frames ``sl`` (all, or one; at the same point of
        their histories) into their ring slot and Gram matrix; returns their history length."""
        m, h, k = self.m, int(self.head[sl][0]), int(self.count[sl][0])
        if not self.has_prev[sl][0]:
            return k
        dF = self.dF[sl]
        np.subtract(f[sl], self.prev_f[sl], out=dF[:, h])
        np.subtract(g[sl], self.prev_g[sl], out=self.dG[sl][:, h])
        k = min(k + 1, m)
        row = _rows_dot(dF[:, :k], dF[:, h])
        gram = self.gram[sl]
        gram[:, h, :k] = row
        gram[:, :k, h] = row
        self.count[sl], self.head[sl] = k, (h + 1) % m
        return k

    def _extrapolate(self, sl: slice, k: int, f, g):
        """``g - theta dG`` of the frames ``sl`` from their least-squares systems (``k`` slots),
        each frame's system solved on its own by :func:`_regularised_solve` (as in its own solve)."""
        f, g = f[sl], g[sl]
        B = len(g)
        if k == 0:
            return g, np.zeros(B, dtype=bool)
        dF, dG = self.dF[sl][:, :k], self.dG[sl][:, :k]
        gram = self.gram[sl][:, :k, :k]
        rhs = _rows_dot(dF, f)
        theta = np.zeros((B, k))
        ok = np.ones(B, dtype=bool)
        for b in range(B):
            t = _regularised_solve(gram[b].copy(), rhs[b])
            if t is None:
                ok[b] = False
            else:
                theta[b] = t
        if not ok.all():
            self.reset(np.arange(self.B)[sl][~ok])
        return g - _combination(theta, dG), ok


def _regularised_solve(A: np.ndarray, rhs: np.ndarray) -> np.ndarray | None:
    """``(A + reg I)^{-1} rhs`` for a small symmetric ``A (k, k)`` (a fresh C-contiguous copy,
    overwritten) with ``reg = 1e-10 * max(trace(A) / k, tiny)``, by LAPACK's ``dgesv`` called
    directly (about 1.4 us against 7 us for ``numpy.linalg.solve`` at ``k = 5``; the same LU with
    partial pivoting: the same bits here); None when ``A`` is singular or the solution not finite."""
    k = A.shape[0]
    trace = 0.0
    for v in A.diagonal().tolist():  # in order, as einsum("bii->b") sums them
        trace += v
    A.ravel()[::k + 1] += 1e-10 * max(trace / k, _TINY)
    _, _, theta, info = _dgesv(A, rhs)
    if info != 0 or not np.isfinite(theta).all():
        return None
    return theta


def _rows_dot(D: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``(B, k)`` inner products of the rows of ``D (B, k, size)`` with ``v (B, size)``.

    One BLAS matrix-vector product per frame (numpy's ``matmul`` on stacks), so a frame's values do
    not depend on the other frames (an ``einsum`` reduces long rows in buffered chunks whose
    boundaries depend on the stack); the solver runs it with BLAS on one thread.
    """
    return np.matmul(D, v[:, :, None])[:, :, 0]


def _combination(theta: np.ndarray, D: np.ndarray) -> np.ndarray:
    """``(B, size)`` combinations ``sum_i theta[b, i] D[b, i]`` (``matmul``, as :func:`_rows_dot`)."""
    return np.matmul(theta[:, None, :], D)[:, 0]


FACTORIZATIONS = ("auto", "splu", "banded", "cholmod")

# "auto" picks the banded Cholesky only for a very narrow band (bandwidth after reverse
# Cuthill-McKee below this), else SuperLU. Measured here (2026-12-16, 2 shared cores): SuperLU's
# solve with 3 right-hand sides took 0.06 ms against the banded 0.23 ms on a 642-vertex
# icosphere (bandwidth 48), 0.54 ms against 1.0 ms on the 2k finger envelope (bandwidth 61); and
# LAPACK's blocked banded factorisation (bandwidth >= 32) calls multi-threaded level-3 BLAS, which
# on the loaded machine took 2.7 s instead of 11 ms (one thread) for a 2k capsule (bandwidth 70).
_BANDED_MAX_BANDWIDTH = 16
def factorize(A: sp.spmatrix, kind: str = "auto", *, background: bool = False):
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
    background : bool
        SuperLU only: factorise in a thread (SuperLU releases the GIL) while the caller goes on;
        the first ``solve`` waits for it, and raises the singular-matrix ``ValueError`` if there
        is one (the one-shot :func:`poe.arap.deform` overlaps it with the solve's start).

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
    A = sp.csc_matrix(A)  # no copy for the csc the solver passes
    rows = A.indices
    cols = np.repeat(np.arange(m), np.diff(A.indptr))
    bandwidth = int(np.max(np.abs(rows - cols))) if A.nnz else 0
    if kind == "banded" or (kind == "auto" and bandwidth < _BANDED_MAX_BANDWIDTH):
        return _banded_cholesky(sp.coo_matrix((A.data, (rows, cols)), shape=A.shape), m, bandwidth), "banded"
    if background:
        return _chunked(_BackgroundSplu(A).solve), "splu"
    return _chunked(_splu(A).solve), "splu"


def _splu(A: sp.csc_matrix):
    """SuperLU of the SPD ``A`` (the options of :func:`factorize`); ValueError if singular."""
    try:
        return spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    except RuntimeError as exc:  # exactly singular
        raise ValueError(f"the free-vertex Laplacian is singular ({exc}); every part of the mesh needs a handle") from exc


class _BackgroundSplu:
    """:func:`_splu` computed in a thread; :meth:`solve` waits for it (SuperLU's factorisation
    releases the GIL, ``SLU_BEGIN_THREADS`` in scipy's ``_superluobject.c``, so on an idle core
    it runs beside the caller's Python work)."""

    def __init__(self, A: sp.csc_matrix):
        self._lu, self._exc = None, None
        self._thread = threading.Thread(target=self._run, args=(A,), name="poe.arap-splu", daemon=True)
        self._thread.start()

    def _run(self, A) -> None:
        try:
            self._lu = _splu(A)
        except BaseException as exc:  # handed to the first solve
            self._exc = exc

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self._lu is None:
            self._thread.join()
            if self._exc is not None:
                raise self._exc
        return self._lu.solve(b)


# SuperLU solves several right-hand sides with level-3 BLAS, which calls OpenBLAS's threads:
# measured here (2026-12-16, 2 shared cores, the 2k finger envelope) 1,283 us per column for 12
# columns against 56 us for 9 (50 us with one BLAS thread); on 2026-12-18 (icosphere(4)) already 6
# and 9 columns were 3-4x slower with two threads. Solves are made in blocks of 9 columns, and
# SmoothedARAP runs them under one_blas_thread (below).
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


class _OneBlasThread:
    """Context manager: the BLAS libraries loaded in the process (OpenBLAS of numpy and scipy, MKL,
    ...) run on one thread inside it, and get their thread counts back on leaving.

    Why: SuperLU solves with several right-hand sides through level-3 BLAS (``dtrsm``, ``dgemm``
    on its supernodes); measured here (2026-12-18, 2 shared cores, icosphere(4) 2,562 vertices)
    OpenBLAS's two threads made a 6-column solve 4x and a 9-column solve 3x slower than one
    thread (22.6 against 5.7 ms, 30.4 against 9.9 ms), and the threaded kernels are where results
    could depend on the thread setting. Uses ``threadpoolctl`` when it is installed (found on the
    first use, about 15 ms once); without it, nothing is pinned. Re-entrant and shared by the
    Python threads of the process: the first to enter pins, the last to leave restores.
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._depth = 0
        self._libs = None
        self._saved: list[int] = []

    def _controllers(self) -> list:
        if self._libs is None:
            try:
                from threadpoolctl import ThreadpoolController
            except ImportError:  # optional: without it the BLAS threads are left as they are
                self._libs = []
            else:
                self._libs = list(ThreadpoolController().select(user_api="blas").lib_controllers)
        return self._libs

    def __enter__(self):
        with self._lock:
            if self._depth == 0:
                libs = self._controllers()
                self._saved = [lib.get_num_threads() for lib in libs]
                for lib, n in zip(libs, self._saved):
                    if n != 1:
                        lib.set_num_threads(1)
            self._depth += 1
        return self

    def __exit__(self, *exc):
        with self._lock:
            self._depth -= 1
            if self._depth == 0:
                for lib, n in zip(self._libs, self._saved):
                    if n != 1:
                        lib.set_num_threads(n)
        return False


one_blas_thread = _OneBlasThread()
"""Process-wide :class:`_OneBlasThread`: ``with one_blas_thread: ...`` runs BLAS on one thread."""
