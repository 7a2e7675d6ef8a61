"""Smoothed-rotation ARAP (Levi & Gotsman 2015) with numpy and scipy.sparse.

Energy (default scheme), for rest positions ``p``, deformed positions ``p'`` and one rotation per
vertex cell::

    E(p', R) = sum_k sum_{j in N(k)} w_kj |(p'_k - p'_j) - R_k (p_k - p_j)|^2
               + lam * A * sum_k sum_{l in N(k)} c_kl |R_k - R_l|_F^2

with the clamped cotangent weights ``w`` of :mod:`poe.arap.weights` (raised to a small floor in the
default scheme, see :class:`SmoothedARAP`), ``A`` the rest surface area,
``N(k)`` all mesh neighbours of ``k`` (every ordered pair appears, so each edge counts twice) and the
rotation-coupling weights ``c_kl`` chosen by ``rotation_weights`` (default ``"valence"``:
``c_kl = (1/|N(k)| + 1/|N(l)|) / 2``, the symmetric form of Open3D's ``1/|N(k)|``).

Default scheme (a descent method: the energy never increases):

1. the handles are placed before the first local step (libigl's order);
2. local step: every rotation minimises a separable majoriser of ``E`` (the smoothing term is
   convex quadratic in the rotation matrices and bounded by ``2 * diag`` of its Laplacian), which
   gives ``R_k = polar(S_k^T + 2 lam A (d_k R_k_old + sum_l c_kl R_l_old))``, ``d_k = sum_l c_kl``.
   The majoriser touches ``E`` at the old rotations, so the step cannot raise the energy; for
   ``lam = 0`` it is the exact ARAP local step;
3. global step: the exact minimiser over the free vertices, one sparse factorisation reused;
4. the iteration is a fixed-point map on the rotations, ``R -> Phi(R)``, that decreases
   ``psi(R) = min_p' E(p', R)``; safeguarded Anderson acceleration (history ``anderson``, default 5)
   extrapolates the rotations' unit quaternions, normalises them, and keeps the result only if
   ``psi`` decreases, else it takes the plain step; the reported energies are ``psi`` after each
   iteration, so they never increase;
5. stop when the relative energy decrease is ``<= tol`` (``tol = 0`` runs exactly ``max_iters``).

``compat="open3d"`` reproduces Open3D 0.20's ``deform_as_rigid_as_possible(energy=Smoothed,
smoothed_alpha=lam)`` step for step (see :mod:`poe.arap.open3d_compat`).

Both schemes run on batches of frames (:mod:`poe.arap.iteration`), through the kernels of
:mod:`poe.arap.kernels`; the result type and the packing of targets and results are in
:mod:`poe.arap.frames`.
"""

from __future__ import annotations

import logging
import warnings

import numpy as np
import scipy.sparse.csgraph as csgraph

from .frames import (ARAPResult, check_options, check_solve_args, concatenate, pack_targets, stack_frames,
                     unpack_result, unpack_single)
from .iteration import solve_default, solve_open3d, solve_single
from .kernels import IterationKernels, edge_energy, frame_dot
from .linalg import factorize, one_blas_thread
from .mesh import connected_parts, edge_graph, mesh_edges, prepare_mesh, validate_handles, validate_positions
from .operators import ARAPOperators, sparse_times_dense
from .warm_start import check_extrapolation, extrapolation_weight, warm_rotations
from .weights import cotangent_laplacian, cotangent_weights

logger = logging.getLogger(__name__)

__all__ = ["ARAPResult", "SmoothedARAP"]

# a batch is solved in groups of about this many cells (frames x vertices): measured here, the
# rotation fit of 64 frames x 2k cells in one go took 2.4x as long per cell as in groups of 4 frames
_BATCH_CELLS = 16384
# from this many vertices a batch is solved frame by frame on the single-frame path (the same bits):
# there the batch path cost more than separate solves (docs/arap.md, "Batches")
_FRAME_BY_FRAME_VERTICES = 2048


class SmoothedARAP:
    """Reusable smoothed-rotation ARAP solver for one mesh and one handle set.

    Weights, operators and the sparse factorisation are computed once here; :meth:`solve` then
    deforms for any handle positions, one frame ``(k, 3)`` or a batch ``(B, k, 3)``. Single calls
    are stateless (the same targets give the same answer whatever was solved before) unless
    ``warm_start=True`` is asked for; :meth:`reset` forgets the warm-start state.

    Meshes: anything with triangles over the vertices is accepted, including non-manifold edges
    (every triangle on an edge contributes to its weight), several components, boundaries,
    vertices on no triangle and degenerate triangles (left out of the weights, one warning).
    **Parts without a handle** (connected by edges of positive weight) are left at their rest
    positions, which minimise their energy, and listed in ``unconstrained_ids`` (here and on every
    result), with one warning. In the default scheme every clamped weight is raised to
    ``weight_floor`` times the mean positive weight, so that obtuse triangles cannot split a
    connected piece into parts; ``compat="open3d"`` keeps Open3D's exact weights (parts split by
    zero weights are then left at rest, where Open3D's own solve is singular).

    Parameters
    ----------
    vertices : (n, 3) float
        Rest positions.
    faces : (m, 3) int
        Triangles (indices into ``vertices``).
    handle_ids : (k,) int
        Distinct vertex ids whose positions are prescribed.
    lam : float
        Smoothing weight ``lam >= 0`` (``0``: plain ARAP, spokes energy). The paper uses 5e-4.
    compat : None or "open3d"
        ``"open3d"`` reproduces Open3D's Smoothed ARAP iteration (Jacobi rotations, starts at the
        rest pose, runs exactly ``max_iters``, reports Open3D's energy with uniform weights).
    rotation_weights : {"valence", "cotangent", "uniform"}
        Coupling weights ``c_kl`` of the smoothing term (default scheme only).
    factorization : {"auto", "splu", "banded", "cholmod"}
        Factorisation of the free-vertex Laplacian, computed once (see
        :func:`poe.arap.linalg.factorize`); the attribute ``factorization`` tells which was used.
    weight_floor : float
        Default scheme: cotangent weights below ``weight_floor * mean(positive weights)`` are
        raised to it (``0``: Open3D's clamping at 0). Ignored with ``compat="open3d"``.

    Attributes
    ----------
    rest : (n, 3) float64
        Rest positions. ``faces`` (m, 3) int64: the faces given.
    handle_ids : (k,) int64
        As given (the order of the rows of ``handle_positions``).
    unconstrained_ids : (u,) int64
        Sorted vertices of the parts without a handle (held at rest).
    free_ids : (n - k - u,) int64
        The vertices the solve moves, sorted.
    edges : (e, 2) int64, weights : (e,) float64
        Undirected edges ``i < j`` and their weights ``w_ij`` as used (after the floor).
    L : (n, n) csr
        ``cotangent_laplacian(n, edges, weights)``.
    area : float
        Rest area of the non-degenerate triangles (``A`` of the energy).
    valence : (n,) float64
        Number of mesh neighbours of each vertex.
    coupling_weights : (2e,) float64
        ``c_kl`` of the ordered edges ``(edges[:, 0], edges[:, 1])``, then the reversed ones
        (used when ``lam > 0``).
    operators : :class:`poe.arap.operators.ARAPOperators`
        The permuted operators: vertex order ``operators.perm`` = ``[free (bandwidth order),
        handle_ids, unconstrained_ids]``, ``operators.nf`` free rows first; ``B``, ``K``, ``G``.
    local_operator : (3n, 4n) csr
        The local-step operator actually used (``operators.G``, or Open3D's in compat mode):
        ``local_operator @ X`` gives the matrices whose polar factors are the new rotations.
    L_fh, L_hh : csr
        Blocks free x constrained and constrained x constrained of the permuted Laplacian.
    factorization : str
        Which factorisation ``solve_free`` uses.

    :meth:`solve_free` solves ``L_ff x = b`` (``b`` of shape ``(nf,)`` or ``(nf, c)``); the local
    step is :class:`poe.arap.polar.RotationFitter` (``fit_rotations``): ``R = argmax trace(R^T M)``.
    The iteration (:mod:`poe.arap.iteration`) sees the solver only through its
    :class:`poe.arap.kernels.IterationKernels`. :meth:`solve` runs BLAS on one thread
    (:data:`poe.arap.linalg.one_blas_thread`).
    """

    def __init__(self, vertices, faces, handle_ids, *, lam: float = 5e-4, compat: str | None = None,
                 rotation_weights: str = "valence", factorization: str = "auto", weight_floor: float = 1e-4,
                 _background_factorization: bool = False):
        # (_background_factorization: private, for deform: SuperLU factorises in a thread while
        # the rest of the set-up and the solve's start run; the first solve waits for it)
        check_options(compat, rotation_weights, factorization)
        lam, weight_floor = float(lam), float(weight_floor)
        if not np.isfinite(lam) or lam < 0:
            raise ValueError(f"lam: expected a finite number >= 0, got {lam}")
        if not np.isfinite(weight_floor) or weight_floor < 0:
            raise ValueError(f"weight_floor: expected a finite number >= 0, got {weight_floor}")
        V, F, Fk, dak, dropped = prepare_mesh(vertices, faces)
        n = V.shape[0]
        h = validate_handles(handle_ids, n)
        if dropped.size:
            warnings.warn(f"faces: {dropped.size} degenerate triangle(s) (zero area or a repeated vertex) "
                          f"left out of the weights, e.g. faces {dropped[:5].tolist()}", UserWarning, stacklevel=2)
        self.rest, self.faces, self.handle_ids = V, F, h
        self.lam, self.compat, self.rotation_weights, self.n = lam, compat, rotation_weights, n
        edges, w = cotangent_weights(V, Fk, mesh_edges(Fk, n), min_weight=0.0, double_areas=dak)
        if compat is None and weight_floor > 0 and len(w):
            pos = w > 0
            w = np.maximum(w, weight_floor * (w[pos].mean() if pos.any() else 1.0))
        self.edges, self.weights = edges, w
        self.area = float(0.5 * dak.sum())
        self._L = None
        self.unconstrained_ids = self._unconstrained(edges, w, h)
        constrained = np.concatenate([h, self.unconstrained_ids])
        is_fixed = np.zeros(n, dtype=bool)
        is_fixed[constrained] = True
        self.free_ids = np.flatnonzero(~is_fixed)
        self.valence = np.bincount(edges.ravel(), minlength=n).astype(np.float64)
        self._setup_operators(V, edges, w, constrained, factorization, _background_factorization)
        # previous solution: the buffer X (positions, rotations; new vertex order), quaternions (4, n)
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        self._prev_q = self._prev_handles = None  # the frame before: quaternions (4, n), handles (3, k)
        logger.debug("SmoothedARAP: n=%d, handles=%d, edges=%d, lam=%g, area=%g", n, len(h), len(edges), lam, self.area)

    def _unconstrained(self, edges, w, h) -> np.ndarray:
        """Vertices of the parts (joined by positive weights) without a handle; one warning."""
        count, labels = connected_parts(self.n, edges, w > 0)
        if count == 1:
            return np.empty(0, dtype=np.int64)
        has_handle = np.zeros(count, dtype=bool)
        has_handle[labels[h]] = True
        ids = np.flatnonzero(~has_handle[labels])
        if ids.size:
            warnings.warn(
                f"handle_ids: {int((~has_handle).sum())} part(s) of the mesh ({ids.size} vertices, e.g. "
                f"{ids[:5].tolist()}) have no handle and stay at their rest positions; see unconstrained_ids",
                UserWarning, stacklevel=3)
        return ids

    def _setup_operators(self, V, edges, w, constrained, factorization, background=False) -> None:
        n, lam = self.n, self.lam
        src = np.concatenate([edges[:, 0], edges[:, 1]])
        dst = np.concatenate([edges[:, 1], edges[:, 0]])
        if self.rotation_weights == "valence":
            cw = 0.5 * (1.0 / self.valence[src] + 1.0 / self.valence[dst])
        elif self.rotation_weights == "cotangent":
            cw = np.concatenate([w, w])
        else:
            cw = np.ones(len(src))
        self.coupling_weights = cw
        lamA = lam * self.area
        # free vertices in reverse Cuthill-McKee order: a small band for the factorisation and
        # neighbours close in memory for the sparse products
        free = self.free_ids
        local = np.full(n, -1)
        local[free] = np.arange(len(free))
        le = local[edges]
        le = le[(le >= 0).all(axis=1)]
        graph = edge_graph(len(free), le)  # sorted columns: RCM's tie-breaks
        order = csgraph.reverse_cuthill_mckee(graph, symmetric_mode=True) if len(free) else free
        ops = ARAPOperators(V, edges, w, free[order], constrained, cw if lam > 0 else None, lamA, defer=True)
        self.operators = ops
        L_ff, self.L_fh, self.L_hh = ops.laplacian_blocks(w)  # in the solver's vertex order
        # L_ff is symmetric: its csr arrays are also its csc arrays
        factor_solve, self.factorization = factorize(L_ff.T, factorization, background=background)
        ops.build()  # K, B, G (beside the factorisation when it runs in the background)
        self.local_operator = ops.compat_G(lamA, self.valence) if self.compat == "open3d" else ops.G
        d = V[edges[:, 0]] - V[edges[:, 1]]
        rest_term = 2.0 * float(np.einsum("e,ei,ei->", w, d, d))  # 2 <V, L V>
        # the iteration's one interface to this solver (own work arrays: see __copy__)
        self._kernels = IterationKernels(ops, self.local_operator, factor_solve, lam=lam, area=self.area,
                                         rest_term=rest_term, valence=self.valence)
        self._factor_solve = factor_solve
        self._pinned_rest = ops.rest[ops.nf + len(self.handle_ids):]

    @property
    def L(self):
        """``(n, n)`` csr cotangent Laplacian of ``edges`` and ``weights`` (original vertex order)."""
        if self._L is None:
            self._L = cotangent_laplacian(self.n, self.edges, self.weights)
        return self._L

    def __copy__(self) -> "SmoothedARAP":
        """A copy sharing the mesh, operators and factorisation, with its own work arrays and its
        own warm-start state (starting from this one's), e.g. one per stream or thread."""
        new = object.__new__(type(self))
        new.__dict__.update(self.__dict__)
        new._kernels = self._kernels.copy()
        return new

    def fork(self) -> "SmoothedARAP":
        """A new solver for another stream: it shares this one's mesh, operators and factorisation
        (nothing is recomputed) and has its own work arrays and no warm-start state."""
        new = self.__copy__()
        new.reset()
        return new

    def solve_free(self, b: np.ndarray) -> np.ndarray:
        """``L_ff^{-1} b`` for ``b (nf,)`` or ``(nf, c)`` (free rows in the order of
        ``operators.perm``), with the one factorisation, BLAS on one thread (see
        :data:`poe.arap.linalg.one_blas_thread`)."""
        with one_blas_thread:
            return self._factor_solve(b)

    # ------------------------------------------------------------------ public
    def energy(self, vertices, rotations) -> float:
        """Full energy of deformed ``vertices (n, 3)`` with ``rotations (n, 3, 3)``, evaluated edge
        by edge (independent of the fast formulas used inside :meth:`solve`).

        In ``compat="open3d"`` mode the smoothing term uses uniform weights (Open3D's report).
        """
        P = validate_positions("vertices", vertices, self.n)
        R = np.asarray(rotations, dtype=np.float64)
        if R.shape != (self.n, 3, 3):
            raise ValueError(f"rotations: expected shape ({self.n}, 3, 3), got {R.shape}")
        kind = "uniform" if self.compat == "open3d" else self.rotation_weights
        return edge_energy(P, R, self.rest, self.edges, self.weights, self.lam * self.area, kind, self.valence)

    def solve(self, handle_positions, *, max_iters: int = 50, tol: float = 1e-6, initial=None,
              warm_start: bool = False, anderson: int = 5, callback=None,
              extrapolation: str = "linear") -> ARAPResult:
        """Deform so that the handles reach ``handle_positions`` (one frame or a batch).

        Parameters
        ----------
        handle_positions : (k, 3) float, or (B, k, 3) for a batch of B frames
            Targets, in the order of ``handle_ids``. A batch is solved with the one factorisation
            (``3B`` right-hand sides per solve, the ``B n`` rotations fitted in one call) and gives
            exactly, frame by frame, what ``B`` separate calls with the same arguments give (same
            iterations, energies, positions and rotations, bit for bit; see docs/arap.md).
        max_iters : int
            Maximum number of local/global iterations (``>= 1``).
        tol : float
            Stop when ``(E_prev - E) <= tol * E_prev`` (per frame); ``0`` runs exactly
            ``max_iters``. Ignored with ``compat="open3d"``, which always runs ``max_iters``.
        initial : (n, 3) float (or (B, n, 3) for a batch), optional
            Start positions (default scheme only); the handles are replaced by their targets.
        warm_start : bool
            Opt-in streaming (single frames only): without ``initial``, start from the rotations
            of this solver's previous solution when there is one (extrapolated in time after two
            warm solutions, ``extrapolation``: successive frames of a stream), else from the rest
            pose. Default False: every call starts from the rest pose (or ``initial``), so the
            answer does not depend on earlier calls. :meth:`reset` forgets the previous solutions.
        anderson : int
            History length of the safeguarded Anderson acceleration of the default scheme
            (``0``: plain local/global iterations). An accelerated step is kept only if it lowers
            the energy, otherwise the plain (descent) step is taken, so the energy never increases.
        callback : callable, optional
            Default scheme, single frames only: ``callback(iteration, vertices, energy)`` after
            every iteration (``iteration`` from 1; ``vertices`` (n, 3) is the current iterate, do
            not modify it), e.g. to record the error per iteration.
        extrapolation : {"linear", "damped", "none"}
            ``warm_start``: how the rotations are extrapolated in time (:mod:`poe.arap.warm_start`).

        Returns
        -------
        ARAPResult
            With a leading frame axis on every field for a batch.
        """
        T, B, batched = pack_targets(handle_positions, len(self.handle_ids), self._pinned_rest)
        max_iters, tol, anderson = check_solve_args(max_iters, tol, anderson, callback)
        extrapolation = check_extrapolation(extrapolation)
        if batched and warm_start:
            raise ValueError("warm_start: not available for a batch (each frame starts from the rest pose or initial)")
        if batched and callback is not None:
            raise ValueError("callback: not available for a batch")
        if batched and self.n >= _FRAME_BY_FRAME_VERTICES and self.compat != "open3d":
            return self._solve_frames(np.asarray(handle_positions), initial, max_iters, tol, anderson)
        chunk = max(1, _BATCH_CELLS // self.n)
        if batched and B > chunk:  # frames are independent: solve cache-sized groups of them
            hp = np.asarray(handle_positions)
            P0 = None if initial is None else np.asarray(initial)
            parts = [self.solve(hp[i:i + chunk], max_iters=max_iters, tol=tol, anderson=anderson,
                                initial=None if P0 is None else P0[i:i + chunk]) for i in range(0, B, chunk)]
            return concatenate(parts)
        with one_blas_thread:  # SuperLU's multi-column kernels: threads slow them down (linalg)
            return self._solve(T, B, batched, initial, warm_start, max_iters, tol, anderson, callback, extrapolation)

    def _solve_frames(self, hp, initial, max_iters, tol, anderson) -> ARAPResult:
        """A batch ``hp (B, k, 3)`` of large frames, one by one on the single-frame path; the
        warm-start state is left as it was (a batch never changes it)."""
        B = len(hp)
        if initial is not None and np.shape(initial) != (B, self.n, 3):
            raise ValueError(f"initial: expected shape ({B}, {self.n}, 3), got {np.shape(initial)}")
        saved = self._last, self._prev_q, self._prev_handles
        try:
            parts = [self.solve(hp[b], max_iters=max_iters, tol=tol, anderson=anderson,
                                initial=None if initial is None else np.asarray(initial)[b]) for b in range(B)]
        finally:
            self._last, self._prev_q, self._prev_handles = saved
        return stack_frames(parts)

    def _solve(self, T, B, batched, initial, warm_start, max_iters, tol, anderson, callback,
               extrapolation="linear") -> ARAPResult:
        ops, kern = self.operators, self._kernels
        LPh, chh = self._handle_terms(T)
        if self.compat == "open3d":
            if initial is not None:
                raise ValueError("initial: not supported with compat='open3d' (Open3D starts at the rest pose)")
            if callback is not None:
                raise ValueError("callback: not supported with compat='open3d'")
            X, energies = solve_open3d(kern, ops.new_buffer(B), T, LPh, chh, max_iters)
            return unpack_result(X, ops, energies, np.zeros(B, dtype=bool), None, batched, self.unconstrained_ids)
        if batched:  # the buffer: positions (solver's vertex order, free first) and rotations
            X = self._start(ops.new_buffer(B), T, initial, True)
            X, energies, converged, rejected, _ = solve_default(kern, X, None, LPh, chh, max_iters, tol, anderson)
            return unpack_result(X, ops, energies, converged, rejected, True, self.unconstrained_ids)
        # one frame: on the transposed buffer, which is also what a stream keeps between frames
        XT, q0 = self._start_single(T, initial, warm_start, extrapolation)
        XT, energies, converged, rejected, q_final = solve_single(kern, XT, q0, np.ascontiguousarray(LPh.T),
                                                                  float(chh[0]), max_iters, tol, anderson, callback)
        self.remember_single(XT, q_final, streaming=initial is None and warm_start)
        return unpack_single(XT, ops, energies, converged, rejected, self.unconstrained_ids)

    def single_start(self, handle_positions, extrapolation: str = "linear"):
        """The start of a warm-started single frame (what :meth:`solve` with ``warm_start=True``
        iterates from, for :mod:`poe.arap.lockstep`): ``(XT (3, 4n), q0 (4, n) or None,
        LPhT (3, nf), chh float)``."""
        T, _, batched = pack_targets(handle_positions, len(self.handle_ids), self._pinned_rest)
        if batched:
            raise ValueError(f"handle_positions: expected shape ({len(self.handle_ids)}, 3), got {np.shape(handle_positions)}")
        LPh, chh = self._handle_terms(T)
        XT, q0 = self._start_single(T, None, True, extrapolation)
        return XT, q0, np.ascontiguousarray(LPh.T), float(chh[0])

    def _handle_terms(self, T: np.ndarray):
        """The targets' terms of the global step: ``L_fh T`` (n_free, 3B) and ``<T, L_hh T>`` (B,)."""
        return sparse_times_dense(self.L_fh, T), frame_dot(T, sparse_times_dense(self.L_hh, T))

    def remember_single(self, XT, q_final, *, streaming: bool) -> None:
        """Keep a single frame's solution ``XT (3, 4n)`` and quaternions for the next warm start
        (``streaming``: a warm-started frame, so the one before it is kept too)."""
        streaming = streaming and self._last is not None
        self._prev_q, self._prev_handles = None, None
        if streaming:  # the frame before this one: its quaternions and handle targets
            self._prev_q, self._prev_handles = self._last[1], self._last[0][:, self.operators.nf:self.n].copy()
        self._last = (XT, q_final)

    def _start_single(self, T, initial, warm_start, extrapolation="linear"):
        """Start of a single-frame solve as the transposed buffer ``XT (3, 4n)``, and the start
        rotations' quaternions when known (warm start; :mod:`poe.arap.warm_start`)."""
        if initial is not None or not warm_start or self._last is None:
            return np.ascontiguousarray(self._start(self.operators.new_buffer(1), T, initial, False).T), None
        n, nf = self.n, self.operators.nf
        XT = self._last[0].copy()
        q0 = self._last[1]
        if self._prev_q is not None:  # streaming: extrapolate the rotations in time
            a = extrapolation_weight(extrapolation, T.T, XT[:, nf:n], self._prev_handles)
            q0 = warm_rotations(XT, q0, self._prev_q, a, n)
        XT[:, nf:n] = T.T
        return XT, q0

    def _start(self, X, T, initial, batched) -> np.ndarray:
        """Start positions and rotations (from scratch) in ``X``, which is returned."""
        ops, n = self.operators, self.n
        B = X.shape[1] // 3
        if initial is not None:
            if batched:
                P0 = np.asarray(initial)
                if P0.shape != (B, n, 3):
                    raise ValueError(f"initial: expected shape ({B}, {n}, 3), got {P0.shape}")
                P0 = validate_positions("initial", P0.reshape(B * n, 3), B * n).reshape(B, n, 3)
                X[:n] = P0[:, ops.perm].transpose(1, 0, 2).reshape(n, 3 * B)
            else:
                X[:n] = validate_positions("initial", initial, n)[ops.perm]
        else:
            X[:n] = np.tile(ops.rest, (1, B))
        X[ops.nf:n] = T
        self._kernels.initial_rotations(X)
        return X

    def reset(self) -> None:
        """Forget the previous solutions (the next ``warm_start=True`` solve starts from the rest pose)."""
        self._last = None
        self._prev_q = self._prev_handles = None
