"""Smoothed-rotation as-rigid-as-possible (ARAP) mesh deformation in numpy/scipy.sparse.

Imports nothing of poe and no optional package (no torch, no open3d), so notebooks can use it
alone::

    from poe.arap import deform, SmoothedARAP
    result = deform(V, F, handle_ids, handle_positions, lam=5e-4)
    solver = SmoothedARAP(V, F, handle_ids, lam=5e-4)   # factorise once
    batch = solver.solve(frames)                        # (B, k, 3): B frames, one factorisation
    for targets in stream:
        result = solver.solve(targets, warm_start=True) # opt-in: start from the previous frame
    solver.reset()                                      # forget it (plain calls are stateless)

Any triangle mesh is accepted (non-manifold edges, several parts, boundaries, stray vertices);
parts without a handle stay at rest and are listed in ``result.unconstrained_ids``.

See docs/arap.md for the energy, the weight conventions and the Open3D compatibility mode.
"""

from .polar import fit_rotations, fit_rotations_svd
from .deform import deform
from .lockstep import solve_streams
from .solver import ARAPResult, SmoothedARAP
from .weights import cotangent_laplacian, cotangent_weights, surface_area, validate_mesh

__all__ = [
    "ARAPResult",
    "SmoothedARAP",
    "deform",
    "solve_streams",
    "fit_rotations",
    "fit_rotations_svd",
    "cotangent_weights",
    "cotangent_laplacian",
    "surface_area",
    "validate_mesh",
]
