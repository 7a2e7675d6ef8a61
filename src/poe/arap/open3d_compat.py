"""Reference runs of Open3D's and libigl's ARAP on numpy arrays (for tests and benchmarks).

Neither package is imported at module import time. Open3D 0.20's Smoothed ARAP, which
``SmoothedARAP(..., compat="open3d")`` reproduces step for step:

* edge weights: mean over adjacent triangles of the cotangent of the opposite angle, clamped at 0;
* the iterate starts at the rest positions (handles not placed before the first local step);
* local step (Jacobi, from the previous iterate): ``S_k = sum_j w_kj e_kj e'_kj^T``; from the second
  iteration on ``S_k <- 2 S_k + (4 lam A / |N(k)|) sum_{l in N(k)} R_l_old^T`` (``N(k)`` all mesh
  neighbours, including those with zero weight); ``R_k`` is the det=+1 polar factor of ``S_k^T``;
* global step: ``L p' = b`` with handle rows replaced by identity rows and
  ``b_i = sum_j (w_ij / 2)(R_i + R_j)(p_i - p_j)``;
* no stopping rule: exactly ``max_iter`` iterations; the logged energy uses uniform rotation weights.
"""

from __future__ import annotations

import numpy as np

from ._optional import require

__all__ = ["open3d_deform", "libigl_arap"]


def open3d_deform(vertices, faces, handle_ids, handle_positions, *, lam: float = 5e-4,
                  max_iters: int = 50, smoothed: bool = True) -> np.ndarray:
    """Run Open3D's ``TriangleMesh.deform_as_rigid_as_possible``.

    Parameters
    ----------
    vertices : (n, 3) float
    faces : (m, 3) int
    handle_ids : (k,) int
    handle_positions : (k, 3) float
    lam : float
        ``smoothed_alpha``.
    max_iters : int
    smoothed : bool
        ``energy=Smoothed`` (else ``Spokes``).

    Returns
    -------
    (n, 3) float64
        Deformed vertices.
    """
    o3d = require("open3d", "open3d", "the Open3D ARAP reference")
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(vertices, dtype=np.float64)),
                                     o3d.utility.Vector3iVector(np.asarray(faces, dtype=np.int32)))
    energy = (o3d.geometry.DeformAsRigidAsPossibleEnergy.Smoothed if smoothed
              else o3d.geometry.DeformAsRigidAsPossibleEnergy.Spokes)
    out = mesh.deform_as_rigid_as_possible(
        o3d.utility.IntVector(np.asarray(handle_ids, dtype=np.int64).tolist()),
        o3d.utility.Vector3dVector(np.asarray(handle_positions, dtype=np.float64)),
        int(max_iters), energy=energy, smoothed_alpha=float(lam))
    return np.asarray(out.vertices)


def libigl_arap(vertices, faces, handle_ids, handle_positions, *, max_iters: int = 50,
                energy: str = "spokes", initial=None, data=None):
    """Run libigl's ARAP (``igl.arap_precomputation`` + ``igl.arap_solve``).

    Parameters
    ----------
    vertices, faces, handle_ids, handle_positions
        As in :func:`open3d_deform`: ``(n, 3)`` float, ``(m, 3)`` int, ``(k,)`` int, ``(k, 3)`` float.
    max_iters : int
        libigl runs exactly this many iterations.
    energy : {"spokes", "spokes_and_rims"}
    initial : (n, 3) float, optional
        Initial guess (default: the rest positions; libigl places the handles first).
    data : igl.ARAPData, optional
        Reuse a precomputation (then ``energy`` and ``max_iters`` of ``data`` are used as set).

    Returns
    -------
    U : (n, 3) float64
    data : igl.ARAPData
    """
    igl = require("igl", "libigl", "the libigl ARAP reference")
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    if data is None:
        data = igl.ARAPData()
        data.energy = (igl.ARAP_ENERGY_TYPE_SPOKES if energy == "spokes"
                       else igl.ARAP_ENERGY_TYPE_SPOKES_AND_RIMS)
        data.max_iter = int(max_iters)
        igl.arap_precomputation(V, np.ascontiguousarray(faces, dtype=np.int64), 3,
                                np.ascontiguousarray(handle_ids, dtype=np.int32), data)
    U0 = V if initial is None else np.ascontiguousarray(initial, dtype=np.float64)
    U = igl.arap_solve(np.ascontiguousarray(handle_positions, dtype=np.float64), data, U0)
    return np.asarray(U), data
