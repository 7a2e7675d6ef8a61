"""Smoothed-rotation ARAP (Levi & Gotsman 2015) with numpy and scipy.sparse.

Energy (default scheme), for rest positions ``p``, deformed positions ``p'`` and one rotation per
vertex cell::

    E(p', R) = sum_k sum_{j in N(k)} w_kj |(p'_k - p'_j) - R_k (p_k - p_j)|^2
               + lam * A * sum_k sum_{l in N(k)} c_kl |R_k - R_l|_F^2

with the clamped cotangent weights ``w`` of :mod:`poe.arap.weights`, ``A`` the rest surface area,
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
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from .linalg import FACTORIZATIONS, AndersonAccelerator, factorize
from .operators import ARAPOperators
from .polar import RotationFitter, quaternions_to_rotations, rotations_to_quaternions
from .weights import (
    cotangent_laplacian,
    cotangent_weights,
    mesh_edges,
    surface_area,
    validate_handles,
    validate_mesh,
    validate_positions,
)

logger = logging.getLogger(__name__)

__all__ = ["ARAPResult", "SmoothedARAP", "deform"]

_COMPAT = (None, "open3d")
_ROTATION_WEIGHTS = ("valence", "cotangent", "uniform")


@dataclass
class ARAPResult:
    """Result of an ARAP solve.

    Attributes
    ----------
    vertices : (n, 3) float64
        Deformed positions (handles exactly at their targets).
    rotations : (n, 3, 3) float64
        Rotation of each vertex cell from the last local step.
    energies : (iterations,) float64
        Full energy (ARAP plus smoothing term) after each iteration.
    iterations : int
        Iterations run.
    converged : bool
        Whether the relative energy decrease fell to ``tol`` or below.
    extra : dict
        Diagnostics (``"anderson_rejected"``: accelerated steps that were rejected).
    """

    vertices: np.ndarray
    rotations: np.ndarray
    energies: np.ndarray
    iterations: int
    converged: bool
    extra: dict = field(default_factory=dict)


class SmoothedARAP:
    """Reusable smoothed-rotation ARAP solver for one mesh and one handle set.

    Weights, operators and the sparse factorisation are computed once here; :meth:`solve` then
    deforms for any handle positions, warm-starting from the previous solution by default.

    Parameters
    ----------
    vertices : (n, 3) float
        Rest positions.
    faces : (m, 3) int
        Triangles (manifold edges, no degenerate triangles, every vertex used).
    handle_ids : (k,) int
        Distinct vertex ids whose positions are prescribed (at least one per connected part).
    lam : float
        Smoothing weight ``lam >= 0`` (``0``: plain ARAP, spokes energy). The paper uses 5e-4.
    compat : None or "open3d"
        ``"open3d"`` reproduces Open3D's Smoothed ARAP iteration (Jacobi rotations, starts at the
        rest pose, runs exactly ``max_iters``, reports Open3D's energy with uniform weights).
    rotation_weights : {"valence", "cotangent", "uniform"}
        Coupling weights ``c_kl`` of the smoothing term (default scheme only).
    factorization : {"auto", "splu", "banded", "cholmod"}
        Factorisation of the free-vertex Laplacian, computed once (see
        :func:`poe.arap.linalg.factorize`): scipy's SuperLU (minimum-degree ordering, symmetric
        mode, no pivoting), LAPACK's banded Cholesky on the reverse Cuthill-McKee order, CHOLMOD
        from the optional scikit-sparse, or ``"auto"``: banded where that is cheaper (small
        meshes), else SuperLU. The attribute ``factorization`` tells which one was used.
    """

    def __init__(self, vertices, faces, handle_ids, *, lam: float = 5e-4, compat: str | None = None,
                 rotation_weights: str = "valence", factorization: str = "auto"):
        if compat not in _COMPAT:
            raise ValueError(f"compat: expected None or 'open3d', got {compat!r}")
        if rotation_weights not in _ROTATION_WEIGHTS:
            raise ValueError(f"rotation_weights: expected one of {_ROTATION_WEIGHTS}, got {rotation_weights!r}")
        if factorization not in FACTORIZATIONS:
            raise ValueError(f"factorization: expected one of {FACTORIZATIONS}, got {factorization!r}")
        lam = float(lam)
        if not np.isfinite(lam) or lam < 0:
            raise ValueError(f"lam: expected a finite number >= 0, got {lam}")
        V, F = validate_mesh(vertices, faces)
        n = V.shape[0]
        h = validate_handles(handle_ids, n)
        self.rest = V
        self.faces = F
        self.handle_ids = h
        self.lam = lam
        self.compat = compat
        self.rotation_weights = rotation_weights
        self.n = n
        me = mesh_edges(F, n)
        edges, w = cotangent_weights(V, F, me, min_weight=0.0)
        self.edges, self.weights = edges, w
        self.area = surface_area(V, F)
        self.L = cotangent_laplacian(n, edges, w)
        is_handle = np.zeros(n, dtype=bool)
        is_handle[h] = True
        self.free_ids = np.flatnonzero(~is_handle)
        self._check_components(edges, w, is_handle)
        valence = np.bincount(edges.ravel(), minlength=n).astype(np.float64)
        self.valence = valence
        src = np.concatenate([edges[:, 0], edges[:, 1]])
        dst = np.concatenate([edges[:, 1], edges[:, 0]])
        if rotation_weights == "valence":
            cw = 0.5 * (1.0 / valence[src] + 1.0 / valence[dst])
        elif rotation_weights == "cotangent":
            cw = np.concatenate([w, w])
        else:
            cw = np.ones(len(src))
        lamA = lam * self.area
        # free vertices in reverse Cuthill-McKee order: a small band for the factorisation and
        # neighbours close in memory for the sparse products
        free = self.free_ids
        L_free = self.L[free][:, free].tocsr()
        order = csgraph.reverse_cuthill_mckee(L_free, symmetric_mode=True) if len(free) else free
        ops = ARAPOperators(V, edges, w, free[order], h, cw if lam > 0 else None, lamA)
        self._ops = ops
        nf = ops.nf
        Lp = self.L[ops.perm][:, ops.perm].tocsr()
        self._L_fh = Lp[:nf, nf:].tocsr()
        self._L_hh = Lp[nf:, nf:].tocsr()
        self._factor_solve, self.factorization = factorize(Lp[:nf, :nf].tocsc(), factorization)
        self._G = ops.compat_G(lamA, valence) if compat == "open3d" else ops.G
        self._fitter = RotationFitter(n)  # reused work arrays
        self._rest_term = 2.0 * float(np.einsum("ij,ij->", V, self.L @ V))
        self._energy_scale = max(self._rest_term, np.finfo(float).tiny)
        self._smooth_const = 12.0 * lamA * ops.coupling_sum
        # previous solution: the buffer X (positions, rotations; new vertex order), quaternions (4, n)
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        self._prev_q: np.ndarray | None = None
        logger.debug("SmoothedARAP: n=%d, handles=%d, edges=%d, lam=%g, area=%g", n, len(h), len(edges), lam, self.area)

    def _check_components(self, edges, w, is_handle):
        pos = w > 0
        g = sp.coo_matrix((np.ones(int(pos.sum())), (edges[pos, 0], edges[pos, 1])), shape=(self.n, self.n))
        ncomp, labels = csgraph.connected_components(g, directed=False)
        has_handle = np.zeros(ncomp, dtype=bool)
        has_handle[labels[is_handle]] = True
        if not has_handle.all():
            missing = np.flatnonzero(~has_handle)
            example = np.flatnonzero(labels == missing[0])[:5].tolist()
            raise ValueError(
                f"handle_ids: {len(missing)} connected part(s) of the mesh (joined by positive cotangent "
                f"weights) have no handle, e.g. vertices {example}; add a handle in each part"
            )

    # ------------------------------------------------------------------ iteration pieces
    def _evaluate(self, X: np.ndarray, LPh: np.ndarray, chh: float):
        """Global step for the rotations in ``X[n:]``; writes the free positions into ``X[:nf]``.

        Returns ``(Mo, E)``: the local-step matrices ``G @ X`` (layout of ``Rmat``) and the energy
        ``E(P, R) = psi(R)`` (ARAP plus smoothing term).
        """
        ops, nf, n = self._ops, self._ops.nf, self.n
        BR = ops.B @ X[n:]  # (n, 3)
        Bq = BR[:nf]
        Pf = self._factor_solve(Bq - LPh)
        X[:nf] = Pf
        Mo = self._G @ X
        # <P, L P> from the solved system L_ff P_f = B_f R - L_fh P_h; sum_k <R_k, S_k^T> = 2 <P, B R>.
        # einsum, not np.vdot/np.dot: multi-threaded BLAS workers spin and slow the rest down
        quad = float(np.einsum("ia,ia->", Pf, Bq)) + float(np.einsum("ia,ia->", Pf, LPh)) + chh
        cross = 2.0 * float(np.einsum("ia,ia->", X[:n], BR))
        # E = 2 quad + rest - 2 <R, S^T> + (smooth_const - <R, R Q>), <R, Mo> = <R, S^T> + <R, R Q>
        E = 2.0 * quad + self._rest_term + self._smooth_const - cross - float(np.einsum("ia,ia->", X[n:], Mo))
        return Mo, E

    def _initial_rotations(self, X: np.ndarray) -> None:
        """Local step at the positions ``X[:n]`` from scratch, written into ``X[n:]`` (a plain fit,
        then one smoothing step when lam > 0)."""
        ops = self._ops
        Rv = ops.rotations_view(X)
        self._fitter.fit(ops.local_view(ops.K @ X[:self.n]), out=Rv)
        if self.lam > 0:
            self._fitter.fit(ops.local_view(self._G @ X), out=Rv)

    def _to_original(self, X: np.ndarray) -> np.ndarray:
        return X[:self.n][self._ops.iperm]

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
        i, j = self.edges[:, 0], self.edges[:, 1]
        src, dst = np.concatenate([i, j]), np.concatenate([j, i])
        wd = np.concatenate([self.weights, self.weights])
        d = (P[src] - P[dst]) - np.einsum("eab,eb->ea", R[src], self.rest[src] - self.rest[dst])
        arap = float(np.sum(wd * np.einsum("ea,ea->e", d, d)))
        if self.lam == 0:
            return arap
        if self.compat == "open3d" or self.rotation_weights == "uniform":
            cw = np.ones(len(src))
        elif self.rotation_weights == "valence":
            cw = 0.5 * (1.0 / self.valence[src] + 1.0 / self.valence[dst])
        else:
            cw = wd
        dr = R[src] - R[dst]
        return arap + self.lam * self.area * float(np.sum(cw * np.einsum("eab,eab->e", dr, dr)))

    def solve(self, handle_positions, *, max_iters: int = 50, tol: float = 1e-6, initial=None,
              warm_start: bool = True, anderson: int = 5, callback=None) -> ARAPResult:
        """Deform so that the handles reach ``handle_positions``.

        Parameters
        ----------
        handle_positions : (k, 3) float
            Targets, in the order of ``handle_ids``.
        max_iters : int
            Maximum number of local/global iterations (``>= 1``).
        tol : float
            Stop when ``(E_prev - E) <= tol * E_prev``; ``0`` runs exactly ``max_iters``.
            Ignored with ``compat="open3d"``, which always runs ``max_iters`` like Open3D.
        initial : (n, 3) float, optional
            Start positions (default scheme only); the handles are replaced by their targets.
        warm_start : bool
            Without ``initial``, start from the rotations of the previous solution of this solver
            when there is one (from their linear extrapolation in time after two solutions:
                successive frames of a stream), else from the rest pose. :meth:`reset` forgets the previous solutions.
        anderson : int
            History length of the safeguarded Anderson acceleration of the default scheme
            (``0``: plain local/global iterations). An accelerated step is kept only if it lowers
            the energy, otherwise the plain (descent) step is taken, so the energy never increases.
        callback : callable, optional
            Default scheme only: ``callback(iteration, vertices, energy)`` after every iteration
            (``iteration`` from 1; ``vertices`` (n, 3) is the current iterate, do not modify it),
            e.g. to record the error per iteration.

        Returns
        -------
        ARAPResult
        """
        if callback is not None and not callable(callback):
            raise ValueError(f"callback: expected a callable or None, got {type(callback).__name__}")
        k = len(self.handle_ids)
        targets = np.asarray(handle_positions)
        if targets.ndim != 2 or targets.shape[1] != 3 or targets.shape[0] != k:
            raise ValueError(f"handle_positions: expected shape ({k}, 3) (one row per handle id), got {targets.shape}")
        targets = validate_positions("handle_positions", targets, k)
        if isinstance(max_iters, bool) or not isinstance(max_iters, (int, np.integer)) or max_iters < 1:
            raise ValueError(f"max_iters: expected an integer >= 1, got {max_iters!r}")
        tol = float(tol)
        if not np.isfinite(tol) or tol < 0:
            raise ValueError(f"tol: expected a finite number >= 0, got {tol}")
        if isinstance(anderson, bool) or not isinstance(anderson, (int, np.integer)) or anderson < 0:
            raise ValueError(f"anderson: expected an integer >= 0, got {anderson!r}")
        ops, n = self._ops, self.n
        LPh = self._L_fh @ targets  # (n_free, 3)
        chh = float(np.einsum("ia,ia->", targets, self._L_hh @ targets))
        X = ops.new_buffer()  # positions (solver's vertex order, free first) and rotations
        if self.compat == "open3d":
            if initial is not None:
                raise ValueError("initial: not supported with compat='open3d' (Open3D starts at the rest pose)")
            if callback is not None:
                raise ValueError("callback: not supported with compat='open3d'")
            return self._solve_open3d(X, targets, LPh, chh, int(max_iters))
        Rv = ops.rotations_view(X)
        q0 = None
        have_rotations = False
        if initial is not None:
            X[:n] = validate_positions("initial", initial, n)[ops.perm]
        elif warm_start and self._last is not None:
            X[...] = self._last[0]
            q0 = self._last[1]
            have_rotations = True
            if self._prev_q is not None:  # streaming: extrapolate the rotations linearly in time
                q_prev = self._prev_q * np.where(np.einsum("an,an->n", self._prev_q, q0) < 0, -1.0, 1.0)
                q_ext = 2.0 * q0 - q_prev
                norm = np.sqrt(np.einsum("an,an->n", q_ext, q_ext))
                if np.all(norm > 0.5):
                    q0 = q_ext / norm
                    quaternions_to_rotations(q0, out=Rv)
        else:
            X[:n] = ops.rest
        X[ops.nf:n] = targets
        if not have_rotations:
            self._initial_rotations(X)
        result, q_final = self._solve_default(X, q0, LPh, chh, int(max_iters), tol, int(anderson), callback)
        streaming = self._last is not None and initial is None and warm_start
        self._prev_q = self._last[1] if streaming else None
        self._last = (X, q_final)
        return result

    def reset(self) -> None:
        """Forget the previous solutions (the next :meth:`solve` starts from the rest pose)."""
        self._last = None
        self._prev_q = None

    # ------------------------------------------------------------------ schemes
    def _solve_default(self, X, q, LPh, chh, max_iters, tol, anderson, callback=None):
        # The iteration is a fixed-point map on the rotations: psi(R) = min_P E(P, R) (exact global
        # step) and Phi(R) = local step at argmin_P E(P, R) from R; psi(Phi(R)) <= psi(R).
        # Anderson acceleration works on the unit quaternions of the rotations (4 numbers each,
        # signs aligned with the current ones); a candidate is normalised back onto SO(3).
        # X[n:] holds the current rotations; returns the result and their quaternions.
        ops, n = self._ops, self.n
        Rv = ops.rotations_view(X)
        accel = AndersonAccelerator(anderson) if anderson > 0 else None
        if accel is not None and q is None:
            q = rotations_to_quaternions(Rv)
        energies: list[float] = []
        converged = False
        rejected = 0
        prev = None
        is_candidate = False
        R_default = q_default = None
        for it in range(max_iters):
            Mo, E = self._evaluate(X, LPh, chh)
            if is_candidate and not E <= prev:  # safeguard: fall back to the plain descent step
                rejected += 1
                accel.reset()
                Rv[...] = R_default
                q = q_default
                Mo, E = self._evaluate(X, LPh, chh)
            energies.append(E)
            if callback is not None:
                callback(len(energies), self._to_original(X), E)
            if tol > 0 and prev is not None and (prev - E <= tol * abs(prev) or E <= 1e-15 * self._energy_scale):
                converged = True
                break
            if it == max_iters - 1:
                break
            prev = E
            is_candidate = False
            if accel is None:  # plain local step, straight into the buffer
                self._fitter.fit(ops.local_view(Mo), out=Rv)
                continue
            R_default = self._fitter.fit(ops.local_view(Mo))
            q_default = rotations_to_quaternions(R_default)
            q_default *= np.where(np.einsum("an,an->n", q_default, q) < 0, -1.0, 1.0)
            cand = accel.step(q.ravel(), q_default.ravel())
            norm = None
            if cand is not None:
                cand = cand.reshape(4, n)
                norm = np.sqrt(np.einsum("an,an->n", cand, cand))
                if not np.all(norm > 1e-8):
                    accel.reset()
                    cand = None
            if cand is None:
                Rv[...] = R_default
                q = q_default
                continue
            q = cand / norm
            quaternions_to_rotations(q, out=Rv)
            is_candidate = True
        if accel is None or q is None:  # plain steps do not track the quaternions
            q = rotations_to_quaternions(Rv)
        res = self._result(X, energies, converged)
        res.extra["anderson_rejected"] = rejected
        return res, q

    def _solve_open3d(self, X, targets, LPh, chh, max_iters) -> ARAPResult:
        ops, n, nf = self._ops, self.n, self._ops.nf
        lamA = self.lam * self.area
        rotation_norms = 6.0 * float(self.valence.sum())  # sum_k sum_{l in N(k)} (|R_k|^2 + |R_l|^2)
        Rv = ops.rotations_view(X)
        X[:n] = ops.rest  # Open3D starts at the rest pose, handles included
        energies: list[float] = []
        for it in range(max_iters):
            # local step from the previous iterate (Jacobi); no smoothing in the first iteration
            # (X[n:] is zero then), where the covariance is not doubled either (same polar factor)
            self._fitter.fit(ops.local_view(self._G @ X), out=Rv)
            # global step, handle rows replaced by identity rows
            BR = ops.B @ X[n:]
            Bq = BR[:nf]
            Pf = self._factor_solve(Bq - LPh)
            X[:nf] = Pf
            X[nf:n] = targets
            # Open3D's energy of (P, R): ARAP plus lam A sum_k sum_{l in N(k)} |R_k - R_l|^2
            quad = float(np.einsum("ia,ia->", Pf, Bq)) + float(np.einsum("ia,ia->", Pf, LPh)) + chh
            E = 2.0 * quad + self._rest_term - 4.0 * float(np.einsum("ia,ia->", X[:n], BR))
            if self.lam > 0:
                R9 = X[n:].reshape(3, n, 3).transpose(1, 0, 2).reshape(n, 9)  # one copy: rows per vertex
                cross = float(np.einsum("ia,ia->", R9, ops.adjacency @ R9))
                E += lamA * (rotation_norms - 2.0 * cross)
            energies.append(E)
        return self._result(X, energies, False)

    def _result(self, X, energies, converged) -> ARAPResult:
        ops, n = self._ops, self.n
        V = X[:n][ops.iperm]
        R = np.ascontiguousarray(ops.rotations_view(X)[:, :, ops.iperm].transpose(2, 0, 1))
        if not (np.all(np.isfinite(V)) and np.all(np.isfinite(R))):
            raise FloatingPointError("ARAP produced non-finite values; check the mesh and handle positions")
        return ARAPResult(vertices=V, rotations=R, energies=np.asarray(energies, dtype=np.float64),
                          iterations=len(energies), converged=bool(converged))


def deform(vertices, faces, handle_ids, handle_positions, *, lam: float = 5e-4, max_iters: int = 50,
           tol: float = 1e-6, compat: str | None = None, rotation_weights: str = "valence",
           factorization: str = "auto", anderson: int = 5) -> ARAPResult:
    """Deform a mesh as rigidly as possible with smoothed rotations (one-shot).

    Parameters
    ----------
    vertices : (n, 3) float
        Rest positions.
    faces : (m, 3) int
    handle_ids : (k,) int
        Distinct prescribed vertices.
    handle_positions : (k, 3) float
        Their targets.
    lam : float
        Smoothing weight (0: plain ARAP).
    max_iters, tol, anderson
        See :meth:`SmoothedARAP.solve`.
    compat : None or "open3d"
        See :class:`SmoothedARAP`.
    rotation_weights, factorization : str
        See :class:`SmoothedARAP`.

    Returns
    -------
    ARAPResult
    """
    solver = SmoothedARAP(vertices, faces, handle_ids, lam=lam, compat=compat, rotation_weights=rotation_weights,
                          factorization=factorization)
    return solver.solve(handle_positions, max_iters=max_iters, tol=tol, anderson=anderson)
