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

from .linalg import AndersonAccelerator, factorize
from .polar import fit_rotations_soa, quaternions_to_rotations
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
    factorization : {"splu", "cholmod"}
        Sparse factorisation of the free-vertex Laplacian, computed once: scipy's SuperLU (COLAMD
        ordering, symmetric mode, no pivoting; measured as fast as CHOLMOD here) or CHOLMOD from
        the optional scikit-sparse.
    """

    def __init__(self, vertices, faces, handle_ids, *, lam: float = 5e-4, compat: str | None = None,
                 rotation_weights: str = "valence", factorization: str = "splu"):
        if compat not in _COMPAT:
            raise ValueError(f"compat: expected None or 'open3d', got {compat!r}")
        if rotation_weights not in _ROTATION_WEIGHTS:
            raise ValueError(f"rotation_weights: expected one of {_ROTATION_WEIGHTS}, got {rotation_weights!r}")
        if factorization not in ("splu", "cholmod"):
            raise ValueError(f"factorization: expected 'splu' or 'cholmod', got {factorization!r}")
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

        i, j = edges[:, 0], edges[:, 1]
        src = np.concatenate([i, j])
        dst = np.concatenate([j, i])
        wd = np.concatenate([w, w])
        e = V[src] - V[dst]  # rest edge of cell src towards dst
        self._adjacency = sp.csr_matrix((np.ones(len(src)), (src, dst)), shape=(n, n))
        valence = np.asarray(self._adjacency.sum(axis=1)).ravel()
        self.valence = valence
        # covariance operator: (C @ P)[a*n + k, b] = (S_k)[a, b],  S_k = sum_j w_kj e_kj e'_kj^T
        rows = np.concatenate([a * n + np.concatenate([src, src]) for a in range(3)])
        cols = np.tile(np.concatenate([src, dst]), 3)
        vals = np.concatenate([np.concatenate([wd * e[:, a], -wd * e[:, a]]) for a in range(3)])
        self._cov = sp.csr_matrix((vals, (rows, cols)), shape=(3 * n, n))
        # right-hand side operator: b[i, a] = sum_c sum_k B[i, c*n + k] R_k[a, c]
        # b_i = sum_j (w_ij / 2) (R_i + R_j) (p_i - p_j)
        rows = np.tile(np.concatenate([src, src]), 3)
        cols = np.concatenate([c * n + np.concatenate([src, dst]) for c in range(3)])
        vals = np.concatenate([np.concatenate([0.5 * wd * e[:, c], 0.5 * wd * e[:, c]]) for c in range(3)])
        B = sp.csr_matrix((vals, (rows, cols)), shape=(n, 3 * n))
        free = self.free_ids
        self._rhs_op_T = B[free].tocsr()  # (n_free, 3n): rhs = this @ R.reshape(3, 3n).T
        Lc = self.L.tocsc()
        self._L_fh = Lc[free][:, h].tocsr()
        self._L_hh = Lc[h][:, h].tocsr()
        self._chh = 0.0
        L_ff = Lc[free][:, free].tocsc()
        self._factor_solve, self.factorization = factorize(L_ff, factorization)
        self._rest_term = 2.0 * float(np.einsum("ij,ij->", V, self.L @ V))
        self._energy_scale = max(self._rest_term, np.finfo(float).tiny)
        # smoothing operators
        lamA = lam * self.area
        if rotation_weights == "valence":
            cw = 0.5 * (1.0 / valence[src] + 1.0 / valence[dst])
        elif rotation_weights == "cotangent":
            cw = wd
        else:
            cw = np.ones(len(src))
        C = sp.csr_matrix((cw, (src, dst)), shape=(n, n))
        d = np.asarray(C.sum(axis=1)).ravel()
        self._smooth_const = 12.0 * lamA * float(d.sum())
        self._Q = (2.0 * lamA * (C + sp.diags(d))).tocsr()  # symmetric
        # Open3D: (4 lam A / |N(k)|) sum_l R_l ; R.reshape(9, n) @ Qc_T
        self._Qc_T = (sp.diags(4.0 * lamA / valence) @ self._adjacency).T.tocsr()
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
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

    # ------------------------------------------------------------------ operators
    def _covariance_T(self, P: np.ndarray) -> np.ndarray:
        """``S_k^T`` for all cells, layout (3, 3, n)."""
        out = self._cov @ P  # (3n, 3): [a*n + k, b] = S_k[a, b]
        return np.ascontiguousarray(out.reshape(3, self.n, 3).transpose(2, 0, 1))

    def _global_step(self, R: np.ndarray, P: np.ndarray, LPh: np.ndarray) -> None:
        rhs = self._rhs_op_T @ np.ascontiguousarray(R.reshape(3, 3 * self.n).T)  # (n_free, 3)
        P[self.free_ids] = self._factor_solve(rhs - LPh.T)

    def _arap_energy(self, P: np.ndarray, R: np.ndarray, MS: np.ndarray) -> float:
        return 2.0 * float(np.einsum("ij,ij->", P, self.L @ P)) + self._rest_term - 2.0 * float(
            np.einsum("abn,abn->", R, MS))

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
        LPh = np.ascontiguousarray((self._L_fh @ targets).T)
        self._chh = float(np.einsum("ia,ia->", targets, self._L_hh @ targets))
        self._LPh_T = np.ascontiguousarray(LPh.T)
        if self.compat == "open3d":
            if initial is not None:
                raise ValueError("initial: not supported with compat='open3d' (Open3D starts at the rest pose)")
            if callback is not None:
                raise ValueError("callback: not supported with compat='open3d'")
            return self._solve_open3d(targets, LPh, int(max_iters))
        R0 = q0 = None
        if initial is not None:
            P = validate_positions("initial", initial, self.n).copy()
        elif warm_start and self._last is not None:
            P, R0, q0 = self._last[0].copy(), self._last[1], self._last[2]
            if self._prev_q is not None:  # streaming: extrapolate the rotations linearly in time
                q_prev = self._prev_q * np.where(np.einsum("an,an->n", self._prev_q, q0) < 0, -1.0, 1.0)
                q_ext = 2.0 * q0 - q_prev
                norm = np.sqrt(np.einsum("an,an->n", q_ext, q_ext))
                if np.all(norm > 0.5):
                    q0 = q_ext / norm
                    R0 = quaternions_to_rotations(q0)
        else:
            P = self.rest.copy()
        P[self.handle_ids] = targets
        if isinstance(anderson, bool) or not isinstance(anderson, (int, np.integer)) or anderson < 0:
            raise ValueError(f"anderson: expected an integer >= 0, got {anderson!r}")
        result, q_final = self._solve_default(P, R0, q0, LPh, int(max_iters), tol, int(anderson), callback)
        streaming = self._last is not None and initial is None and warm_start
        self._prev_q = self._last[2] if streaming else None
        self._last = (result.vertices.copy(), np.ascontiguousarray(result.rotations.transpose(1, 2, 0)), q_final)
        return result

    def reset(self) -> None:
        """Forget the previous solutions (the next :meth:`solve` starts from the rest pose)."""
        self._last = None
        self._prev_q = None

    # ------------------------------------------------------------------ schemes
    def _rot_Q(self, R: np.ndarray) -> np.ndarray:
        # Q is symmetric: R @ Q = (Q @ R^T)^T (a CSR product, cheaper than dense @ sparse)
        out = self._Q @ np.ascontiguousarray(R.reshape(9, self.n).T)
        return np.ascontiguousarray(out.T).reshape(3, 3, self.n)

    def _initial_rotations(self, P: np.ndarray) -> np.ndarray:
        """Local step at ``P`` from scratch (plain fit, then one smoothing step when lam > 0)."""
        MS = self._covariance_T(P)
        R = fit_rotations_soa(MS)
        if self.lam > 0:
            R = fit_rotations_soa(MS + self._rot_Q(R))
        return R

    def _evaluate(self, R: np.ndarray, LPh: np.ndarray, template: np.ndarray):
        """Global step for rotations ``R``: returns ``(P, MS, RQ, E)``, ``E = E(P, R) = psi(R)``."""
        P = template.copy()
        free = self.free_ids
        Bq = self._rhs_op_T @ np.ascontiguousarray(R.reshape(3, 3 * self.n).T)  # (n_free, 3): B_f R
        Pf = self._factor_solve(Bq - self._LPh_T)
        P[free] = Pf
        # <P, L P> from the solved system: L_ff P_f = B_f R - L_fh P_h
        # einsum, not np.vdot/np.dot: multi-threaded BLAS workers spin and slow the rest down
        quad = float(np.einsum("ia,ia->", Pf, Bq)) + float(np.einsum("ia,ia->", Pf, self._LPh_T)) + self._chh
        MS = self._covariance_T(P)
        E = 2.0 * quad + self._rest_term - 2.0 * float(np.einsum("abn,abn->", R, MS))
        RQ = None
        if self.lam > 0:
            RQ = self._rot_Q(R)
            E += self._smooth_const - float(np.einsum("abn,abn->", R, RQ))
        return P, MS, RQ, E

    def _solve_default(self, P0, R, q, LPh, max_iters, tol, anderson, callback=None):
        # The iteration is a fixed-point map on the rotations: psi(R) = min_P E(P, R) (exact global
        # step) and Phi(R) = local step at argmin_P E(P, R) from R; psi(Phi(R)) <= psi(R).
        # Anderson acceleration works on the unit quaternions of the rotations (4 numbers each,
        # signs aligned with the current ones); a candidate is normalised back onto SO(3).
        # Returns the result and the quaternions of its rotations.
        if R is None:
            R = self._initial_rotations(P0)
            q = None
        accel = AndersonAccelerator(anderson) if anderson > 0 else None
        if q is None:
            q = fit_rotations_soa(R, return_quaternions=True)[1]
        energies: list[float] = []
        converged = False
        rejected = 0
        prev = None
        is_candidate = False
        R_default = R
        q_default = q
        R_acc, q_acc = R, q
        P = P0
        for _ in range(max_iters):
            P, MS, RQ, E = self._evaluate(R, LPh, P0)
            if is_candidate and not E <= prev:  # safeguard: fall back to the plain descent step
                rejected += 1
                accel.reset()
                R, q = R_default, q_default
                P, MS, RQ, E = self._evaluate(R, LPh, P0)
            R_acc, q_acc = R, q
            energies.append(E)
            if callback is not None:
                callback(len(energies), P, E)
            if tol > 0 and prev is not None and (prev - E <= tol * abs(prev) or E <= 1e-15 * self._energy_scale):
                converged = True
                break
            prev = E
            M = MS + RQ if RQ is not None else MS
            is_candidate = False
            R_default, q_default = fit_rotations_soa(M, return_quaternions=True)
            if accel is None:
                R, q = R_default, q_default
                continue
            q_default *= np.where(np.einsum("an,an->n", q_default, q) < 0, -1.0, 1.0)
            cand = accel.step(q.ravel(), q_default.ravel())
            if cand is None:
                R, q = R_default, q_default
                continue
            cand = cand.reshape(4, self.n)
            norm = np.sqrt(np.einsum("an,an->n", cand, cand))
            if not np.all(norm > 1e-8):
                accel.reset()
                R, q = R_default, q_default
                continue
            q = cand / norm
            R = quaternions_to_rotations(q)
            is_candidate = True
        res = self._result(P, R_acc, energies, converged)
        res.extra["anderson_rejected"] = rejected
        return res, q_acc

    def _solve_open3d(self, targets, LPh, max_iters) -> ARAPResult:
        P = self.rest.copy()
        smooth = self.lam > 0
        lamA = self.lam * self.area
        energies: list[float] = []
        R = None
        for it in range(max_iters + 1):
            MS = self._covariance_T(P)
            RN = None
            if R is not None:
                E = self._arap_energy(P, R, MS)
                if smooth:
                    RN = (R.reshape(9, self.n) @ self._Qc_T).reshape(3, 3, self.n)
                    # sum_k sum_{l in N(k)} <R_k, R_l> from RN = (4 lam A / |N(k)|) sum_l R_l
                    cross = float(np.einsum("abn,abn,n->", R, RN, self.valence)) / (4.0 * lamA)
                    E += lamA * (6.0 * float(self.valence.sum()) - 2.0 * cross)
                energies.append(E)
            if it == max_iters:
                break
            if RN is not None:
                M = 2.0 * MS + RN
            else:
                M = MS
            R = fit_rotations_soa(M)
            self._global_step(R, P, LPh)
            P[self.handle_ids] = targets
        return self._result(P, R, energies, False)

    def _result(self, P, R, energies, converged) -> ARAPResult:
        if not (np.all(np.isfinite(P)) and np.all(np.isfinite(R))):
            raise FloatingPointError("ARAP produced non-finite values; check the mesh and handle positions")
        return ARAPResult(vertices=P, rotations=np.ascontiguousarray(R.transpose(2, 0, 1)),
                          energies=np.asarray(energies, dtype=np.float64), iterations=len(energies),
                          converged=bool(converged))


def deform(vertices, faces, handle_ids, handle_positions, *, lam: float = 5e-4, max_iters: int = 50,
           tol: float = 1e-6, compat: str | None = None, rotation_weights: str = "valence",
           factorization: str = "splu", anderson: int = 5) -> ARAPResult:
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
