"""The two iteration schemes of :class:`poe.arap.SmoothedARAP`, on a batch of ``B`` frames at once.

A single solve is the batch ``B = 1``. Every frame has the same mesh, handles and factorisation;
its targets differ. The work buffer is ``X (4n, 3B)``: column ``3 f + a`` holds coordinate ``a``
of frame ``f`` (rows as in :mod:`poe.arap.operators`), so one sparse product or one solve with
``3B`` right-hand sides serves every frame, and the local step fits the ``B n`` rotations in one
call. Each frame keeps its own energies, Anderson history, safeguard decisions and stopping test,
and every kernel (:class:`poe.arap.kernels.IterationKernels`, the one interface used here) gives a
frame the same bits as in a solve of that frame alone, so a batch gives, frame by frame, exactly
what ``B`` separate solves give: the same iterations, energies, positions and rotations.
"""

from __future__ import annotations

import numpy as np

from .kernels import IterationKernels, frame_columns, frame_dot
from .operators import sparse_times_dense
from .polar import _MIN, _einsum, quaternions_to_rotations, rotations_to_quaternions

__all__ = ["accelerated_step", "solve_default", "solve_open3d", "solve_single"]


def _per_frame(q: np.ndarray, B: int) -> np.ndarray:
    """``(4, B n)`` quaternions as one ``(B, 4n)`` vector per frame (and back with ``_per_cell``)."""
    return q.reshape(4, B, -1).transpose(1, 0, 2).reshape(B, -1)


def _per_cell(v: np.ndarray, B: int) -> np.ndarray:
    return v.reshape(B, 4, -1).transpose(1, 0, 2).reshape(4, -1)


class _Batch:
    """The frames still iterating: their buffer columns, targets terms and histories."""

    def __init__(self, X, LPh, chh):
        self.X, self.LPh, self.chh = X, LPh, chh
        self.frames = np.arange(X.shape[1] // 3)

    @property
    def B(self) -> int:
        return len(self.frames)

    def keep(self, keep: np.ndarray) -> np.ndarray:
        cols = frame_columns(np.flatnonzero(keep))
        self.X, self.LPh, self.chh = self.X[:, cols], self.LPh[:, cols], self.chh[keep]
        self.frames = self.frames[keep]
        return cols


def solve_default(kern: IterationKernels, X, q, LPh, chh, max_iters: int, tol: float, anderson: int, callback=None):
    """Default scheme (descent, safeguarded Anderson on the rotations' quaternions) for all the
    frames of ``X``; ``X[n:]`` holds their start rotations, ``q`` their quaternions or None.

    Returns ``(X, energies (B, iterations) with NaN after a frame stopped, converged (B,),
    rejected (B,), q)``: ``X`` with every frame's final state, ``q`` the final quaternions when
    they are tracked (``B = 1``; else None).
    """
    n = kern.n
    B0 = X.shape[1] // 3
    if B0 == 1:  # the same arithmetic without the batch bookkeeping (small meshes: it is most of the time)
        XT, energies, converged, rejected, q = solve_single(kern, np.ascontiguousarray(X.T), q,
                                                            np.ascontiguousarray(LPh.T), float(chh[0]),
                                                            max_iters, tol, anderson, callback)
        X[...] = XT.T
        return X, energies, converged, rejected, q
    full = X
    act = _Batch(X, LPh, chh)
    accel = kern.accelerator(anderson, B0) if anderson > 0 else None
    if accel is not None and q is None:
        q = rotations_to_quaternions(kern.rotations(X))
    history: list[tuple[np.ndarray, np.ndarray]] = []
    converged = np.zeros(B0, dtype=bool)
    rejected = np.zeros(B0, dtype=np.int64)
    prev = None
    is_cand = np.zeros(B0, dtype=bool)
    R_default = q_default = None
    for it in range(max_iters):
        Mo, E = kern.evaluate(act.X, act.LPh, act.chh)
        bad = is_cand & ~(E <= prev) if prev is not None else is_cand
        if bad.any():  # safeguard: those frames fall back to the plain descent step
            rejected[act.frames[bad]] += 1
            accel.reset(bad)
            Rall = np.where(_cell_mask(bad, n), R_default, kern.rotations(act.X))
            kern.put_rotations(act.X, Rall)
            q = np.where(_cell_mask(bad, n)[0], q_default, q)
            cols = frame_columns(np.flatnonzero(bad))
            Xb = act.X[:, cols]
            Mob, Eb = kern.evaluate(Xb, act.LPh[:, cols], act.chh[bad])
            act.X[:, cols] = Xb
            Mo[:, cols] = Mob
            E[bad] = Eb
        history.append((act.frames, E.copy()))
        if callback is not None:
            callback(it + 1, kern.to_original(act.X), float(E[0]))
        done = None
        if tol > 0 and prev is not None:
            done = (prev - E <= tol * np.abs(prev)) | (E <= 1e-15 * kern.energy_scale)
            converged[act.frames[done]] = True
        if it == max_iters - 1:
            break
        if done is not None:
            if done.any():
                keep = ~done
                if not keep.any() and act.X is full:  # every frame done, none dropped before
                    break
                full[:, frame_columns(act.frames[done])] = act.X[:, frame_columns(np.flatnonzero(done))]
                if not keep.any():
                    act.X = None
                    break
                cols = act.keep(keep)
                Mo, E, is_cand = Mo[:, cols], E[keep], is_cand[keep]
                if accel is not None:
                    accel.keep(keep)
                    q = _per_cell(_per_frame(q, len(keep))[keep], act.B)
        prev = E
        R_default, q_default, q, is_cand = _local_step(kern, act, Mo, q, accel)
    if act.X is not None and act.X is not full:
        full[:, frame_columns(act.frames)] = act.X
    if accel is not None:
        kern.release_accelerator(accel)
    energies = np.full((B0, len(history)), np.nan)
    for i, (frames, E) in enumerate(history):
        energies[frames, i] = E
    if B0 > 1:
        q = None
    elif accel is None or q is None:  # plain steps do not track the quaternions
        q = rotations_to_quaternions(kern.rotations(full))
    return full, energies, converged, rejected, q


def solve_single(kern: IterationKernels, XT, q, LPhT, chh: float, max_iters: int, tol: float, anderson: int,
                 callback=None):
    """:func:`solve_default` for one frame held by rows: ``XT (3, 4n)`` is the buffer transposed
    (C-contiguous; one row per coordinate, so that the products, the rotation fit and the rotations
    work on contiguous rows), ``LPhT (3, nf)``, ``chh`` a float. The same kernels and the same
    floating-point operations in the same order as a frame of a batch (the same bits), with Python
    scalars for the energies and decisions instead of per-frame arrays.

    Returns ``(XT, energies (1, iterations), converged (1,), rejected (1,), q)``.
    """
    n = kern.n
    Rv = XT[:, n:].reshape(3, 3, n)  # R[a, b, l], a view
    accel = kern.accelerator(anderson, 1) if anderson > 0 else None
    if accel is not None and q is None:
        q = rotations_to_quaternions(Rv)
    energies: list[float] = []
    converged, rejected, prev, is_cand = False, 0, None, False
    R_default = q_default = None
    scale_zero = 1e-15 * kern.energy_scale
    for it in range(max_iters):
        MoT, E = kern.evaluate_rows(XT, LPhT, chh)
        if is_cand and not E <= prev:  # safeguard: the plain descent step instead
            rejected += 1
            accel.reset()
            Rv[...] = R_default
            q = q_default
            MoT, E = kern.evaluate_rows(XT, LPhT, chh)
        energies.append(E)
        if callback is not None:
            callback(it + 1, XT[:, :n].T[kern.operators.iperm], E)
        if tol > 0 and prev is not None and (prev - E <= tol * abs(prev) or E <= scale_zero):
            converged = True
            break
        if it == max_iters - 1:
            break
        prev = E
        M = MoT.reshape(3, 3, n)
        if accel is None:
            kern.fit(M, out=Rv)
            continue
        R_default = kern.fit(M)
        q, is_cand, q_default = accelerated_step(accel, q, R_default, Rv)
    if accel is not None:
        kern.release_accelerator(accel)
    if accel is None or q is None:  # plain steps do not track the quaternions
        q = rotations_to_quaternions(Rv)
    return XT, np.array([energies]), np.array([converged]), np.array([rejected], dtype=np.int64), q


def accelerated_step(accel, q: np.ndarray, R_default: np.ndarray, Rv: np.ndarray):
    """One frame's accelerated local step: the Anderson candidate from the quaternions ``q (4, n)``
    and those of the plain step's rotations ``R_default (3, 3, n)``, kept when every normalised
    quaternion is defined, else the plain step; the rotations written into ``Rv``. Returns
    ``(q, is_candidate, q_default)``."""
    q_default = rotations_to_quaternions(R_default)
    np.negative(q_default, out=q_default, where=_einsum("an,an->n", q_default, q) < 0)
    cand = accel.step_single(q.reshape(-1), q_default.reshape(-1))
    if cand is not None:
        cand = cand.reshape(4, -1)
        norm = np.sqrt(_einsum("an,an->n", cand, cand))
        if _MIN(norm) > 1e-8:  # (norm > 1e-8).all(), NaN included, in one reduction
            q_new = cand / norm
            quaternions_to_rotations(q_new, out=Rv)
            return q_new, True, q_default
        accel.reset()
    Rv[...] = R_default
    return q_default, False, q_default


def _cell_mask(frames: np.ndarray, n: int) -> np.ndarray:
    """``(1, 1, B n)`` mask of the cells of the frames where ``frames (B,) bool`` holds."""
    return np.repeat(frames, n)[None, None, :]


def _local_step(kern: IterationKernels, act: _Batch, Mo: np.ndarray, q, accel):
    """Local step of every active frame, written into ``act.X``; with acceleration, the Anderson
    candidate where there is one. Returns ``(R_default, q_default, q, is_candidate)``."""
    n, B = kern.n, act.B
    if accel is None:  # plain local step, straight into the buffer
        kern.fit(kern.local_view(Mo), out=kern.rotations_view(act.X))
        return None, None, q, np.zeros(B, dtype=bool)
    R_default = kern.fit(kern.local_view(Mo)).reshape(3, 3, -1)
    q_default = rotations_to_quaternions(R_default)
    q_default *= np.where(_einsum("an,an->n", q_default, q) < 0, -1.0, 1.0)
    cand, ok = accel.step(_per_frame(q, B), _per_frame(q_default, B))
    cand = _per_cell(cand, B)
    norm = np.sqrt(_einsum("an,an->n", cand, cand))
    good_norm = (norm > 1e-8).reshape(B, n).all(axis=1)
    if (ok & ~good_norm).any():
        accel.reset(ok & ~good_norm)
    ok &= good_norm
    if not ok.any():
        kern.put_rotations(act.X, R_default)
        return R_default, q_default, q_default, ok
    if ok.all():
        q_new = cand / norm
        Rv = kern.rotations_view(act.X)
        # straight into the buffer (a batch: the (3, 3, B, n) view, from (4, B, n) quaternions)
        quaternions_to_rotations(q_new if Rv.ndim == 3 else q_new.reshape(4, B, n), out=Rv)
        return R_default, q_default, q_new, ok
    mask = _cell_mask(ok, n)
    q_new = np.where(mask[0], cand / np.where(mask[0, 0], norm, 1.0), q_default)
    kern.put_rotations(act.X, np.where(mask, quaternions_to_rotations(q_new), R_default))
    return R_default, q_default, q_new, ok


def solve_open3d(kern: IterationKernels, X, T, LPh, chh, max_iters: int):
    """Open3D 0.20's Smoothed ARAP iteration for all the frames of ``X`` (rest-pose start, Jacobi
    rotations, exactly ``max_iters`` iterations). Returns ``(X, energies (B, max_iters))``."""
    ops, n, nf = kern.operators, kern.n, kern.nf
    B = X.shape[1] // 3
    Rv = kern.rotations_view(X)
    X[:n] = np.tile(ops.rest, (1, B))  # Open3D starts at the rest pose, handles included
    energies = np.empty((B, max_iters))
    for it in range(max_iters):
        # local step from the previous iterate (Jacobi); no smoothing in the first iteration
        # (X[n:] is zero then), where the covariance is not doubled either (same polar factor)
        kern.fit(ops.local_view(sparse_times_dense(kern.local_operator, X)), out=Rv)
        # global step, handle rows replaced by identity rows
        BR = sparse_times_dense(ops.B, X[n:])
        Bq = BR[:nf]
        Pf = kern.solve_frames(Bq - LPh)
        X[:nf] = Pf
        X[nf:n] = T
        # Open3D's energy of (P, R): ARAP plus lam A sum_k sum_{l in N(k)} |R_k - R_l|^2
        E = 2.0 * (frame_dot(Pf, Bq) + frame_dot(Pf, LPh) + chh) + kern.rest_term - 4.0 * frame_dot(X[:n], BR)
        if kern.lam > 0:
            R9 = X[n:].reshape(3, n, 3 * B).transpose(1, 0, 2).reshape(n, 9 * B)  # rows per vertex
            AR = sparse_times_dense(ops.adjacency, R9)
            # per frame in one fixed order (as frame_dot): the same bits whatever B
            cross = np.add.reduce((R9 * AR).reshape(n, 3, B, 3).transpose(2, 0, 1, 3).reshape(B, -1), axis=1)
            E = E + kern.lam_area * (kern.rotation_norms - 2.0 * cross)
        energies[:, it] = E
    return X, energies
