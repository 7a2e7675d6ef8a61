"""Several warm-started streams of one mesh, one frame each, in lockstep.

A gripper runs one ARAP stream per finger, every finger with the same rest mesh and handles but
its own targets and its own previous solution. :func:`solve_streams` solves the next frame of all
of them together: every stream's frame takes its own iterations (its start, Anderson history,
safeguard decisions and stopping test), but the two sparse products of an iteration run for all
the frames at once (``3B`` columns: one pass over each operator's indices instead of ``B``) and
their rotations are fitted in one call. Each stream gets exactly, bit for bit, what its own
``solver.solve(targets, warm_start=True)`` gives, and is left in the same state (tested).

Measured here on a 3-finger gripper's envelope (1,929 vertices, 3 iterations; docs/gripper.md,
"Timings"): the products of 9 columns cost about as much as those of 3, so the lockstep saves the
per-stream share of the products and of the rotation fit.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .frames import ARAPResult, check_solve_args, unpack_single
from .kernels import IterationKernels, frame_columns
from .linalg import AndersonAccelerator, one_blas_thread
from .iteration import accelerated_step
from .polar import rotations_to_quaternions
from .warm_start import check_extrapolation

__all__ = ["solve_streams", "solve_lockstep"]


def solve_streams(solvers: Sequence, handle_positions, *, max_iters: int = 50, tol: float = 1e-6,
                  anderson: int = 5, extrapolation: str = "linear") -> list[ARAPResult]:
    """The next frame of several streams: ``solvers[i].solve(handle_positions[i], warm_start=True,
    ...)`` for every ``i``, the same results and the same state afterwards, computed together.

    Parameters
    ----------
    solvers : sequence of :class:`poe.arap.SmoothedARAP`
        One per stream, each holding its stream's previous solution (a solver without one starts
        from the rest pose, as its own warm-started call would). Solvers that share one mesh
        setup (:meth:`~poe.arap.SmoothedARAP.fork` of one solver: the same ``operators``) and the
        default scheme run in lockstep; any other is solved on its own.
    handle_positions : (B, k, 3) float, or a sequence of B (k, 3) arrays
        Each stream's targets, in the order of its ``handle_ids``.
    max_iters, tol, anderson, extrapolation
        As :meth:`poe.arap.SmoothedARAP.solve` (``warm_start=True``).

    Returns
    -------
    list of ARAPResult
        One per stream, in the order of ``solvers``.
    """
    solvers = list(solvers)
    if not solvers:
        raise ValueError("solvers: expected at least one SmoothedARAP")
    if len({id(s) for s in solvers}) != len(solvers):
        raise ValueError("solvers: expected one solver per stream (a solver holds its stream's state; fork() one "
                         "for each), got the same solver twice")
    if isinstance(handle_positions, np.ndarray) and handle_positions.ndim != 3:
        raise ValueError(f"handle_positions: expected shape ({len(solvers)}, k, 3), got {handle_positions.shape}")
    if len(handle_positions) != len(solvers):
        raise ValueError(f"handle_positions: expected {len(solvers)} frames (one per solver), got {len(handle_positions)}")
    max_iters, tol, anderson = check_solve_args(max_iters, tol, anderson, None)
    extrapolation = check_extrapolation(extrapolation)
    lead = solvers[0]
    together = [i for i, s in enumerate(solvers) if s.operators is lead.operators and s.compat is None]
    results: list[ARAPResult | None] = [None] * len(solvers)
    if len(together) < 2:
        together = []
    for i, s in enumerate(solvers):
        if i not in together:
            results[i] = s.solve(handle_positions[i], max_iters=max_iters, tol=tol, anderson=anderson,
                                 warm_start=True, extrapolation=extrapolation)
    if together:
        group = [solvers[i] for i in together]
        for i, r in zip(together, _solve_group(group, [handle_positions[i] for i in together],
                                               max_iters, tol, anderson, extrapolation)):
            results[i] = r
    return results


def _solve_group(solvers, handle_positions, max_iters, tol, anderson, extrapolation) -> list[ARAPResult]:
    """:func:`solve_streams` for solvers sharing one ``operators`` (the default scheme)."""
    starts = [s.single_start(h, extrapolation) for s, h in zip(solvers, handle_positions)]
    kern = solvers[0]._kernels
    with one_blas_thread:
        frames = solve_lockstep(kern, [st[0] for st in starts], [st[1] for st in starts],
                                [st[2] for st in starts], [st[3] for st in starts], max_iters, tol, anderson)
    out = []
    for s, (XT, energies, converged, rejected, q) in zip(solvers, frames):
        s.remember_single(XT, q, streaming=True)
        out.append(unpack_single(XT, s.operators, energies, converged, rejected, s.unconstrained_ids))
    return out


class _Columns:
    """The frames still iterating, side by side in one column buffer ``X (4n, 3b)``."""

    def __init__(self, XTs: list, LPhTs: list, chh: list, n: int):
        self.n, self.frames = n, list(range(len(XTs)))
        self.X = np.empty((XTs[0].shape[1], 3 * len(XTs)))
        self.LPh = np.empty((LPhTs[0].shape[1], 3 * len(XTs)))
        for j, (XT, LPhT) in enumerate(zip(XTs, LPhTs)):
            self.X[:, 3 * j:3 * j + 3] = XT.T
            self.LPh[:, 3 * j:3 * j + 3] = LPhT.T
        self.chh = np.array(chh, dtype=np.float64)
        self._views()

    def _views(self) -> None:
        self.XT = [self.X[:, 3 * j:3 * j + 3].T for j in range(len(self.frames))]  # (3, 4n) each
        self.Rv = [XT[:, self.n:].reshape(3, 3, self.n) for XT in self.XT]

    def keep(self, going: list, final: list) -> None:
        """Keep the columns ``going`` (positions); the other frames' buffers go to ``final``."""
        for j, f in enumerate(self.frames):
            if j not in going:
                final[f] = np.ascontiguousarray(self.XT[j])
        if len(going) < len(self.frames):
            c = frame_columns(going)
            self.X, self.LPh, self.chh = np.ascontiguousarray(self.X[:, c]), self.LPh[:, c], self.chh[going]
            self.frames = [self.frames[j] for j in going]
            self._views()


def solve_lockstep(kern: IterationKernels, XTs: list, qs: list, LPhTs: list, chh: list, max_iters: int, tol: float,
                   anderson: int) -> list[tuple]:
    """:func:`poe.arap.iteration.solve_single` for each of ``B`` frames, given as their row
    buffers ``XTs`` (``(3, 4n)`` each, not modified), start quaternions ``qs`` (``(4, n)`` or
    None each), ``LPhTs`` (``(3, nf)`` each) and ``chh`` (floats): the same operations frame by
    frame, on views of one column buffer, so that the global steps
    (:meth:`IterationKernels.evaluate`: the sparse products in one pass over each operator, the
    energies in one reduction) and the rotation fit run for all the frames still iterating at
    once.

    Returns one ``(XT (3, 4n), energies (1, iterations), converged (1,), rejected (1,), q)`` per frame.
    """
    B, n = len(XTs), kern.n
    cols = _Columns(XTs, LPhTs, chh, n)
    accel = [AndersonAccelerator(anderson, 1, 4 * n) if anderson > 0 else None for _ in range(B)]
    q = [qs[f] if accel[f] is None or qs[f] is not None else rotations_to_quaternions(cols.Rv[f]) for f in range(B)]
    energies: list[list[float]] = [[] for _ in range(B)]
    converged, rejected, prev, is_cand = [False] * B, [0] * B, [None] * B, [False] * B
    R_default, q_default, final = [None] * B, [None] * B, [None] * B
    scale_zero = 1e-15 * kern.energy_scale
    for it in range(max_iters):
        active = cols.frames
        Mo, E = kern.evaluate(cols.X, cols.LPh, cols.chh)
        going = []
        for j, f in enumerate(active):
            if is_cand[f] and not E[j] <= prev[f]:  # safeguard: the plain descent step instead
                rejected[f] += 1
                accel[f].reset()
                cols.Rv[j][...] = R_default[f]
                q[f] = q_default[f]
                c = slice(3 * j, 3 * j + 3)
                Xj = np.ascontiguousarray(cols.X[:, c])
                Moj, Ej = kern.evaluate(Xj, np.ascontiguousarray(cols.LPh[:, c]), cols.chh[j:j + 1])
                cols.X[:, c] = Xj
                Mo[:, 3 * j:3 * j + 3], E[j] = Moj, Ej[0]
            energies[f].append(E[j])
            if tol > 0 and prev[f] is not None and (prev[f] - E[j] <= tol * abs(prev[f]) or E[j] <= scale_zero):
                converged[f] = True
            else:
                going.append(j)
        if it == max_iters - 1 or not going:
            break
        for j in going:
            prev[active[j]] = E[j]
        if len(going) < len(active):
            Mo = Mo[:, frame_columns(going)]
        cols.keep(going, final)
        R = kern.fit(kern.local_view(Mo))
        for j, f in enumerate(cols.frames):
            Rf = R if R.ndim == 3 else R[:, :, j]
            if accel[f] is None:
                cols.Rv[j][...] = Rf
            else:
                R_default[f] = np.array(Rf)
                q[f], is_cand[f], q_default[f] = accelerated_step(accel[f], q[f], R_default[f], cols.Rv[j])
    cols.keep([], final)
    for f in range(B):
        if accel[f] is None or q[f] is None:  # plain steps do not track the quaternions
            q[f] = rotations_to_quaternions(final[f][:, n:].reshape(3, 3, n))
    return [(final[f], np.array([energies[f]]), np.array([converged[f]]), np.array([rejected[f]], dtype=np.int64),
             q[f]) for f in range(B)]
