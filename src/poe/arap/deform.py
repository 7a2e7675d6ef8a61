"""One-shot smoothed ARAP: :func:`deform` (a :class:`poe.arap.SmoothedARAP` used once)."""

from __future__ import annotations

from .frames import ARAPResult
from .solver import SmoothedARAP

__all__ = ["deform"]


def deform(vertices, faces, handle_ids, handle_positions, *, lam: float = 5e-4, max_iters: int = 50,
           tol: float = 1e-6, compat: str | None = None, rotation_weights: str = "valence",
           factorization: str = "auto", anderson: int = 5, weight_floor: float = 1e-4) -> ARAPResult:
    """Deform a mesh as rigidly as possible with smoothed rotations (one-shot).

    Parameters
    ----------
    vertices : (n, 3) float
        Rest positions.
    faces : (m, 3) int
    handle_ids : (k,) int
        Distinct prescribed vertices.
    handle_positions : (k, 3) float, or (B, k, 3) for a batch
        Their targets.
    lam : float
        Smoothing weight (0: plain ARAP).
    max_iters, tol, anderson
        See :meth:`SmoothedARAP.solve`.
    compat : None or "open3d"
        See :class:`SmoothedARAP`.
    rotation_weights, factorization, weight_floor
        See :class:`SmoothedARAP`.

    Returns
    -------
    ARAPResult
        ``unconstrained_ids`` lists the vertices of parts without a handle (left at rest).
    """
    solver = SmoothedARAP(vertices, faces, handle_ids, lam=lam, compat=compat, rotation_weights=rotation_weights,
                          factorization=factorization, weight_floor=weight_floor, _background_factorization=True)
    return solver.solve(handle_positions, max_iters=max_iters, tol=tol, anderson=anderson)
