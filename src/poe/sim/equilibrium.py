"""Quasi-static equilibrium of the finger: elastic body + tendon cables + probe contact.

Each tendon is a constant-tension cable along its channel (potential ``T * l(x)``) driven to a
commanded pull-in ``delta``, with the tendon's series compliance ``1/k``: the tension is the
multiplier of ``l0 - l(x) = delta - T / k`` with ``T >= 0`` (a slack cable carries nothing).
Eliminating ``T = k * max(0, l(x) - l0 + delta)`` turns this into one minimisation::

    Pi(x) = E_elastic(x) + sum_c k_c / 2 * max(0, l_c(x) - l0_c + delta_c)^2 + E_contact(x)

whose gradient carries exactly ``T_c * dl_c/dx`` and whose Hessian is ``T_c * d2l_c/dx2`` plus
the rank-one ``k_c * dl_c dl_c^T`` (handled with a Woodbury update of one sparse LU of the
sparse part).  Newton steps use the exact tangent with an Armijo backtracking on ``Pi`` and fall
back to the PSD-projected tangent when the exact one gives no descent; no step may invert an
element.  Continuing from the previous state of a trajectory it needs 3-8 iterations.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .fem import ElasticBody
from .tendons import Cable

logger = logging.getLogger(__name__)

__all__ = ["EquilibriumResult", "solve_equilibrium", "total_energy"]


@dataclass
class EquilibriumResult:
    """Outcome of :func:`solve_equilibrium`.

    Attributes
    ----------
    x : (p, 3) float64
        Deformed node positions.
    tensions : (m,) float64
        Cable tensions (N).
    iterations : int
    converged : bool
    residual : float
        Final max nodal force residual over the free dofs (N).
    history : list of float
        Residual per iteration.
    """

    x: np.ndarray
    tensions: np.ndarray
    iterations: int
    converged: bool
    residual: float
    history: list = field(default_factory=list)


def _stretch(cables, x, targets):
    return np.array([c.length(x) - c.rest_length + t for c, t in zip(cables, targets)])


def total_energy(body: ElasticBody, x: np.ndarray, cables, targets, stiff, contacts) -> float:
    """``Pi(x)`` (N mm); ``inf`` when an element is inverted."""
    e = body.energy(x)
    if not np.isfinite(e):
        return e
    gap = np.maximum(_stretch(cables, x, targets), 0.0) if len(cables) else np.zeros(0)
    e += float(np.sum(0.5 * stiff * gap**2))
    for contact in contacts:
        if hasattr(contact, "energy"):
            e += contact.energy(x)
        else:  # a dead load given by its constant gradient
            g, _ = contact.gradient_hessian(x)
            e += float(np.dot(g, x.ravel()))
    return e


def _cable_arguments(m: int, targets, cable_stiffness) -> tuple[np.ndarray, np.ndarray]:
    """``targets (m,)`` (zeros when None) and ``stiffness (m,)``, checked."""
    targets = np.zeros(m) if targets is None else np.asarray(targets, dtype=float)
    if targets.shape != (m,):
        raise ValueError(f"targets: expected shape ({m},), got {targets.shape}")
    stiff = np.broadcast_to(np.asarray(cable_stiffness, dtype=float), (m,)).copy()
    if m and not (np.all(np.isfinite(stiff)) and np.all(stiff > 0)):
        raise ValueError(f"cable_stiffness: expected finite values > 0, got {stiff}")
    return targets, stiff


def _gradient_hessian(body, x, cables, targets, stiff, contacts, project):
    """Gradient ``(3p,)`` and sparse Hessian of ``Pi`` at ``x`` without the taut cables' rank-one
    terms (kept apart for the Woodbury update); returns ``(g, A, taut (t,) int, grads)`` with
    ``grads[c]`` the length gradient of each taut cable ``c``."""
    m = len(cables)
    g, A = body.gradient_hessian(x, hessian=True, project=project)
    T = np.maximum(_stretch(cables, x, targets), 0.0) * stiff if m else np.zeros(0)
    taut = np.flatnonzero(T > 0)
    grads = {}
    for c in range(m):
        if T[c] > 0:
            gl, Hl = cables[c].gradient_hessian(x)
            A = A + T[c] * Hl
            g = g + T[c] * gl
            grads[c] = gl
    for contact in contacts:
        gc, Hc = contact.gradient_hessian(x)
        g = g + gc
        A = A + Hc
    return g, A, taut, grads


def _newton_step(A, gf, free_idx, cable_grads, cable_stiff) -> np.ndarray:
    """Solve ``(A_ff + sum_c k_c dl_c dl_c^T) y = gf`` on the free dofs (SuperLU for ``A_ff``,
    Woodbury for the cables' rank-one terms)."""
    K = A[free_idx][:, free_idx].tocsc()
    lu = spla.splu(K + sp.identity(K.shape[0], format="csc") * 1e-10, permc_spec="MMD_AT_PLUS_A")
    y = lu.solve(gf)
    if cable_grads:  # Woodbury for the rank-one terms k_c dl_c dl_c^T
        G = np.stack([gl[free_idx] for gl in cable_grads], axis=1)
        Z = lu.solve(G)
        S = np.diag(1.0 / cable_stiff) + G.T @ Z
        y = y - Z @ np.linalg.solve(S, G.T @ y)
    return y


def _line_search(energy_of, body, x, dx, energy, slope, alpha):
    """Backtracking (12 halvings at most) from ``alpha`` with the Armijo test and a valid mesh
    (``min_jacobian > 0.02``); returns ``(accepted, x_new, energy_new, alpha)``."""
    xn, en = x, energy
    for _ in range(12):
        xn = x + alpha * dx
        if body.min_jacobian(xn) > 0.02:
            en = energy_of(xn)
            # Armijo, with a round-off allowance once the decrease is below float resolution.
            if en <= energy + 1e-4 * alpha * slope or abs(en - energy) <= 1e-11 * max(1.0, abs(energy)):
                return True, xn, en, alpha
        alpha *= 0.5
    return False, xn, en, alpha


def solve_equilibrium(body: ElasticBody, x0: np.ndarray, free: np.ndarray, cables: list[Cable] = (),
                      targets: np.ndarray | None = None,
                      cable_stiffness: np.ndarray | float = 40.0, contacts: list = (),
                      tol_force: float = 2e-3, tol_length: float = 2e-3, max_iter: int = 30,
                      max_step: float = 8.0) -> EquilibriumResult:
    """Minimise ``Pi`` from the initial guess ``x0``.

    Parameters
    ----------
    body : ElasticBody
    x0 : (p, 3) float
        Initial node positions (the previous state of the trajectory, or the rest nodes).
    free : (3p,) bool
        Free degrees of freedom; the others stay at ``x0``.
    cables : list of Cable
    targets : (m,) float
        Commanded pull-in of each cable in mm (negative: let out).
    cable_stiffness : float or (m,) float
        Series stiffness of each tendon (N/mm), finite and > 0.
    contacts : list
        Extra energy terms with ``energy(x)`` and ``gradient_hessian(x)`` (e.g. SphereContact).
    tol_force : float
        Convergence tolerance on the max nodal force residual (N).
    tol_length : float
        Tolerance (mm) on the Newton step length, an extra stopping test.
    max_iter : int
    max_step : float
        Largest node displacement per Newton step (mm).
    """
    m = len(cables)
    targets, stiff = _cable_arguments(m, targets, cable_stiffness)
    free = np.asarray(free, dtype=bool)
    free_idx = np.flatnonzero(free)
    x = np.array(x0, dtype=np.float64, copy=True)
    history: list[float] = []
    converged = False
    res = np.inf
    it = 0
    project = False
    energy = total_energy(body, x, cables, targets, stiff, contacts)

    def energy_of(y):
        return total_energy(body, y, cables, targets, stiff, contacts)

    for it in range(1, max_iter + 1):
        g, A, taut, grads = _gradient_hessian(body, x, cables, targets, stiff, contacts, project)
        gf = g[free_idx]
        res = float(np.abs(gf).max()) if gf.size else 0.0
        history.append(res)
        if res < tol_force:
            converged = True
            break
        dx = np.zeros(x.size)
        dx[free_idx] = -_newton_step(A, gf, free_idx, [grads[c] for c in taut], stiff[taut])
        slope = float(np.dot(g, dx))
        if not slope < 0:
            if project:
                logger.debug("no descent direction at iteration %d", it)
                break
            project = True
            continue
        dx = dx.reshape(-1, 3)
        biggest = float(np.linalg.norm(dx, axis=1).max())
        alpha = min(1.0, max_step / biggest) if biggest > 0 else 1.0
        accepted, xn, en, alpha = _line_search(energy_of, body, x, dx, energy, slope, alpha)
        if not accepted:
            if project:
                logger.debug("line search failed at iteration %d", it)
                break
            project = True
            continue
        project = False
        x, energy = xn, en
        if alpha * biggest < 1e-3 * tol_length and res < 10 * tol_force:
            converged = True
            break
    T = np.maximum(_stretch(cables, x, targets), 0.0) * stiff if m else np.zeros(0)
    return EquilibriumResult(x=x, tensions=T, iterations=it, converged=converged, residual=res, history=history)
