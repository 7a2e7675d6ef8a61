"""The per-iteration kernels of :class:`poe.arap.SmoothedARAP`: the one interface through which the
iteration schemes of :mod:`poe.arap.iteration` use a solver.

Every kernel works on the buffer ``X (4n, 3B)`` of :mod:`poe.arap.operators` (column ``3 f + a``:
coordinate ``a`` of frame ``f``) and gives each frame, bit for bit, what it gives that frame alone
(``B = 1``): sparse products treat every column alike; the sparse solve takes each frame's three
columns on their own (SuperLU's multi-column path rounds differently with more columns and is the
one that threads); the per-frame inner products sum each frame's entries in one fixed order; the
rotation fit is cell by cell (:class:`poe.arap.polar.RotationFitter` stops Newton's method per
cell); the Anderson accelerator steps each frame as a single-frame one would.
"""

from __future__ import annotations

import numpy as np

from .linalg import AndersonAccelerator
from .operators import ARAPOperators, sparse_times_dense, sparse_times_rows
from .polar import RotationFitter

__all__ = ["IterationKernels", "edge_energy", "frame_columns", "frame_dot"]


def frame_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-frame inner products ``(B,)`` of two ``(rows, 3B)`` arrays.

    Frame ``f``'s products are laid out contiguously in a fresh array coordinate by coordinate
    (``(3, rows)``: the order of the transposed buffer of a single-frame solve, see
    :func:`_dot_rows`) and summed along that one axis (numpy's pairwise sum), the same for every
    ``B``: a frame's value does not depend on the other frames (an ``einsum`` over
    ``(rows, B, 3)`` sums in an order that does, and ``einsum`` on a view can depend on where the
    view starts in memory).
    """
    rows, B = a.shape[0], a.shape[1] // 3
    prod = (a * b).reshape(rows, B, 3).transpose(1, 2, 0).reshape(B, 3 * rows)
    return np.add.reduce(prod, axis=1)


def _dot_rows(aT: np.ndarray, bT: np.ndarray) -> float:
    """:func:`frame_dot` of one frame given transposed, ``(3, rows)`` C-contiguous, as a float:
    the same products in the same order (one contiguous row), the same sum. (Until 2026-12-24 the
    sums ran row by row, ``(rows, 3)``; on the transposed buffer that order needs a transposing
    copy, 45 us per product at 2.5k vertices.)"""
    return float(np.add.reduce((aT * bT).ravel()))


def frame_columns(frames) -> np.ndarray:
    """The buffer columns ``(3 len(frames),)`` of the given frame indices."""
    return (3 * np.asarray(frames, dtype=np.int64)[:, None] + np.arange(3)).ravel()


class IterationKernels:
    """The pieces of one local/global iteration for one mesh and handle set.

    Parameters
    ----------
    operators : :class:`poe.arap.operators.ARAPOperators`
    local_operator : (3n, 4n) csr
        ``local_operator @ X`` gives the matrices whose polar factors are the new rotations.
    solve : callable
        ``solve(b)`` for ``b (nf, c)``: ``L_ff^{-1} b`` (the factorisation, not pinned).
    lam, area : float
        Smoothing weight and rest area (``lam_area = lam * area``).
    rest_term : float
        ``2 <V, L V>`` of the rest positions.
    valence : (n,) float64
        Number of neighbours of each vertex (original order).

    Attributes
    ----------
    n, nf : int
        Vertices, free vertices.
    operators, local_operator, lam, lam_area, rest_term
        As given.
    smooth_const : float
        ``12 lam A sum_kl c_kl``: the smoothing term's constant part for rotations.
    energy_scale : float
        ``rest_term`` (at least the smallest positive float): an energy below ``1e-15`` of it is zero.
    rotation_norms : float
        ``6 sum_k |N(k)|``: Open3D's ``sum_k sum_l (|R_k|^2 + |R_l|^2)``.
    """

    def __init__(self, operators: ARAPOperators, local_operator, solve, *, lam: float, area: float,
                 rest_term: float, valence: np.ndarray):
        self.operators, self.local_operator, self._solve = operators, local_operator, solve
        self.n, self.nf = operators.n, operators.nf
        self.lam, self.lam_area, self.rest_term = lam, lam * area, rest_term
        self.smooth_const = 12.0 * self.lam_area * operators.coupling_sum
        self.energy_scale = max(rest_term, np.finfo(float).tiny)
        self.rotation_norms = 6.0 * float(valence.sum())
        self._const = self.rest_term + self.smooth_const  # the energy's constant part
        self._fitters: dict[int, RotationFitter] = {1: RotationFitter(self.n)}  # work arrays per batch size
        self._single_accelerator: AndersonAccelerator | None = None  # reused by single-frame solves

    def copy(self) -> "IterationKernels":
        """The same kernels with their own work arrays (for a solver used from another thread)."""
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new._fitters = {1: RotationFitter(self.n)}
        new._single_accelerator = None
        return new

    # ------------------------------------------------------------------ global step
    def solve_frames(self, rhs: np.ndarray) -> np.ndarray:
        """``L_ff^{-1} rhs`` for ``rhs (nf, 3B)``, frame by frame (three columns per solve)."""
        B = rhs.shape[1] // 3
        if B == 1:
            return self._solve(rhs)
        out = np.empty(rhs.shape)
        for f in range(B):
            out[:, 3 * f:3 * f + 3] = self._solve(np.asfortranarray(rhs[:, 3 * f:3 * f + 3]))  # SuperLU's layout
        return out

    def evaluate(self, X: np.ndarray, LPh: np.ndarray, chh: np.ndarray):
        """Global step for the rotations in ``X[n:]``; writes the free positions into ``X[:nf]``.

        ``LPh (nf, 3B)`` is ``L_fh`` times the targets, ``chh (B,)`` the targets' own
        ``<T, L_hh T>``. Returns ``(Mo, E)``: the local-step matrices ``local_operator @ X``
        (layout of ``Rmat``) and the energy ``E(P, R) = psi(R)`` (ARAP plus smoothing) of each
        frame, ``(B,)``.
        """
        ops, nf, n = self.operators, self.nf, self.n
        BR = sparse_times_dense(ops.B, X[n:])  # (n, 3B)
        Bq = BR[:nf]
        Pf = self.solve_frames(Bq - LPh)
        X[:nf] = Pf
        Mo = sparse_times_dense(self.local_operator, X)
        # <P, L P> from the solved system L_ff P_f = B_f R - L_fh P_h; sum_k <R_k, S_k^T> = 2 <P, B R>
        quad = frame_dot(Pf, Bq + LPh) + chh
        cross = 2.0 * frame_dot(X[:n], BR)
        # E = 2 quad + rest - 2 <R, S^T> + (smooth_const - <R, R Q>), <R, Mo> = <R, S^T> + <R, R Q>
        E = 2.0 * quad + (self.rest_term + self.smooth_const) - cross - frame_dot(X[n:], Mo)
        return Mo, E

    def evaluate_rows(self, XT: np.ndarray, LPhT: np.ndarray, chh: float):
        """:meth:`evaluate` for one frame held by rows: ``XT (3, 4n)`` is the buffer ``X``
        transposed (C-contiguous), ``LPhT (3, nf)``, ``chh`` a float. The same values, bit for bit
        (the products sum in the same order, the energy's inner products as :func:`frame_dot`
        sums them); returns ``(MoT (3, 3n), E float)``, ``MoT`` the local-step matrices
        transposed (``MoT.reshape(3, 3, n)`` is ``local_view(Mo)``)."""
        nf, n = self.nf, self.n
        BRT = sparse_times_rows(self.operators.B, XT[:, n:])
        BqT = BRT[:, :nf]
        Pf = self._solve((BqT - LPhT).T)  # (nf, 3), Fortran order: SuperLU's own layout
        PfT = Pf.T
        XT[:, :nf] = PfT
        MoT = sparse_times_rows(self.local_operator, XT)
        quad = _dot_rows(PfT, BqT + LPhT) + chh
        cross = 2.0 * _dot_rows(XT[:, :n], BRT)
        return MoT, 2.0 * quad + self._const - cross - _dot_rows(XT[:, n:], MoT)

    # ------------------------------------------------------------------ local step
    def fit(self, M: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Best-fit rotations of ``M (3, 3, n)`` or, for a batch, ``(3, 3, B, n)``."""
        return self._fitter(1 if M.ndim == 3 else M.shape[2]).fit(M, out=out)

    def _fitter(self, B: int) -> RotationFitter:
        if B not in self._fitters:
            if len(self._fitters) > 3:  # keep the single-frame one and a few batch sizes
                for key in [k for k in self._fitters if k != 1][:2]:
                    del self._fitters[key]
            self._fitters[B] = RotationFitter(B * self.n)
        return self._fitters[B]

    def initial_rotations(self, X: np.ndarray) -> None:
        """Local step at the positions ``X[:n]`` from scratch, written into ``X[n:]`` (a plain fit,
        then one smoothing step when lam > 0)."""
        ops = self.operators
        Rv = ops.rotations_view(X)
        self.fit(ops.local_view(sparse_times_dense(ops.K, X[:self.n])), out=Rv)
        if self.lam > 0:
            self.fit(ops.local_view(sparse_times_dense(self.local_operator, X)), out=Rv)

    def local_view(self, Mo: np.ndarray) -> np.ndarray:
        """``(3, 3, n)`` (one frame) or ``(3, 3, B, n)`` view of local-step matrices ``Mo``."""
        return self.operators.local_view(Mo)

    def rotations_view(self, X: np.ndarray) -> np.ndarray:
        """The rotations of the buffer, ``(3, 3, n)`` or ``(3, 3, B, n)`` (a view)."""
        return self.operators.rotations_view(X)

    def rotations(self, X: np.ndarray) -> np.ndarray:
        """Rotations of the buffer as ``(3, 3, B n)`` (a view for one frame, else a copy)."""
        R = self.operators.rotations_view(X)
        return R if R.ndim == 3 else R.reshape(3, 3, -1)

    def put_rotations(self, X: np.ndarray, R: np.ndarray) -> None:
        """Write rotations ``(3, 3, B n)`` into the buffer."""
        Rv = self.operators.rotations_view(X)
        Rv[...] = R if Rv.ndim == 3 else R.reshape(Rv.shape)

    def to_original(self, X: np.ndarray) -> np.ndarray:
        """Positions ``(n, 3)`` of a one-frame buffer in the original vertex order."""
        return X[:self.n][self.operators.iperm]

    # ------------------------------------------------------------------ acceleration
    def accelerator(self, m: int, B: int) -> AndersonAccelerator:
        """An Anderson accelerator with no history for ``B`` frames (single frames: the work
        arrays of an earlier solve, reset, taken out until :meth:`release_accelerator` gives them
        back, so that a solve started from a callback gets its own)."""
        if B != 1:
            return AndersonAccelerator(m, B, 4 * self.n)
        acc, self._single_accelerator = self._single_accelerator, None
        if acc is None or acc.m != m or acc.B != 1:
            return AndersonAccelerator(m, 1, 4 * self.n)
        acc.reset()
        return acc

    def release_accelerator(self, acc: AndersonAccelerator) -> None:
        """Give a single-frame accelerator back for reuse."""
        if acc.B == 1:
            self._single_accelerator = acc


def edge_energy(P, R, rest, edges, weights, smooth_scale: float, rotation_weights: str, valence) -> float:
    """Smoothed-ARAP energy of positions ``P (n, 3)`` with rotations ``R (n, 3, 3)``, edge by edge
    over both directions of ``edges (m, 2)`` with cotangent ``weights (m,)`` (the reference formula,
    independent of the solver's fast one). ``smooth_scale`` is ``lam * area`` (0: no smoothing term);
    ``rotation_weights`` ``"uniform"``, ``"valence"`` (``valence (n,)``) or else the cotangent ones."""
    i, j = edges[:, 0], edges[:, 1]
    src, dst = np.concatenate([i, j]), np.concatenate([j, i])
    wd = np.concatenate([weights, weights])
    d = (P[src] - P[dst]) - np.einsum("eab,eb->ea", R[src], rest[src] - rest[dst])
    arap = float(np.sum(wd * np.einsum("ea,ea->e", d, d)))
    if smooth_scale == 0:
        return arap
    if rotation_weights == "uniform":
        cw = np.ones(len(src))
    elif rotation_weights == "valence":
        cw = 0.5 * (1.0 / valence[src] + 1.0 / valence[dst])
    else:
        cw = wd
    dr = R[src] - R[dst]
    return arap + smooth_scale * float(np.sum(cw * np.einsum("eab,eab->e", dr, dr)))
