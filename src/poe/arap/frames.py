"""What goes in and out of :class:`poe.arap.solver.SmoothedARAP`: the result type, the targets
packed into the solver's buffer columns, the buffer unpacked into results (original vertex order),
the results of groups of frames joined, and the checks of the options and solve arguments.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .linalg import FACTORIZATIONS
from .mesh import validate_positions

__all__ = ["ARAPResult", "pack_targets", "unpack_result", "unpack_single", "concatenate", "stack_frames",
           "check_options", "check_solve_args"]

_COMPAT = (None, "open3d")
_ROTATION_WEIGHTS = ("valence", "cotangent", "uniform")


@dataclass
class ARAPResult:
    """Result of an ARAP solve (one frame, or a batch of ``B`` frames: then every field has a
    leading frame axis).

    Attributes
    ----------
    vertices : (n, 3) float64, or (B, n, 3)
        Deformed positions (handles exactly at their targets; :attr:`unconstrained_ids` at rest).
    rotations : (n, 3, 3) float64, or (B, n, 3, 3)
        Rotation of each vertex cell from the last local step.
    energies : (iterations,) float64, or (B, max iterations) with NaN after a frame stopped
        Full energy (ARAP plus smoothing term) after each iteration.
    iterations : int, or (B,) int64
        Iterations run.
    converged : bool, or (B,) bool
        Whether the relative energy decrease fell to ``tol`` or below.
    unconstrained_ids : (u,) int64
        Vertices of the parts of the mesh that have no handle (left at rest, see
        :class:`SmoothedARAP`); empty when every part has one.
    extra : dict
        Diagnostics (``"anderson_rejected"``: accelerated steps that were rejected, per frame).
    """

    vertices: np.ndarray
    rotations: np.ndarray
    energies: np.ndarray
    iterations: int | np.ndarray
    converged: bool | np.ndarray
    unconstrained_ids: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    extra: dict = field(default_factory=dict)


def pack_targets(handle_positions, k: int, pinned_rest: np.ndarray):
    """Targets of ``k`` handles as ``(k + u, 3B)`` buffer columns, the ``u`` unconstrained vertices at
    ``pinned_rest (u, 3)``; returns ``(T, B, batched)``.

    ``handle_positions`` is one frame ``(k, 3)`` (``B = 1``, ``batched`` False) or ``(B, k, 3)``.
    """
    t = np.asarray(handle_positions)
    batched = t.ndim == 3
    if batched:
        if t.shape[1:] != (k, 3) or t.shape[0] == 0:
            raise ValueError(f"handle_positions: expected shape (B, {k}, 3) with B >= 1 (one row per "
                             f"handle id), got {t.shape}")
        B = t.shape[0]
        if np.issubdtype(t.dtype, np.number) and not np.isfinite(t).all():
            bad = np.flatnonzero(~np.isfinite(t).all(axis=(1, 2)))
            raise ValueError(f"handle_positions: contains NaN or inf (frames {bad[:10].tolist()})")
        t = validate_positions("handle_positions", t.reshape(B * k, 3), B * k)
        T = t.reshape(B, k, 3).transpose(1, 0, 2).reshape(k, 3 * B)
    else:
        if t.ndim != 2 or t.shape != (k, 3):
            raise ValueError(f"handle_positions: expected shape ({k}, 3) (one row per handle id), got {t.shape}")
        B, T = 1, validate_positions("handle_positions", t, k)
    if len(pinned_rest):
        T = np.vstack([T, np.tile(pinned_rest, (1, B))])
    return T, B, batched


def unpack_result(X, ops, energies, converged, rejected, batched: bool, unconstrained_ids) -> ARAPResult:
    """The :class:`ARAPResult` of the solver's buffer ``X`` ((n + 3n, 3B), vertex order ``ops.perm``)
    in the original vertex order; ``energies`` (B, iterations) with NaN after a frame stopped."""
    n = len(ops.perm)
    B = X.shape[1] // 3
    if not np.isfinite(X).all():
        raise FloatingPointError("ARAP produced non-finite values; check the mesh and handle positions")
    iterations = np.isfinite(energies).sum(axis=1)
    extra = {} if rejected is None else {"anderson_rejected": rejected if batched else int(rejected[0])}
    if not batched:  # R[l, a, b] = X[n + b n + l, a]: one gather (C-contiguous), straight from the buffer
        R = np.take(X[n:].reshape(3, n, 3).transpose(1, 2, 0), ops.iperm, axis=0)
        return ARAPResult(vertices=X[:n][ops.iperm], rotations=R, energies=energies[0].copy(),
                          iterations=int(iterations[0]), converged=bool(converged[0]),
                          unconstrained_ids=unconstrained_ids, extra=extra)
    V = X[:n].reshape(n, B, 3)[ops.iperm].transpose(1, 0, 2)
    # (B, n, a, b): one contiguous transpose, then the gather (a copy) in the original order
    R = np.ascontiguousarray(X[n:].reshape(3, n, B, 3).transpose(2, 1, 3, 0))[:, ops.iperm]
    return ARAPResult(vertices=np.ascontiguousarray(V), rotations=R, energies=energies, iterations=iterations,
                      converged=converged, unconstrained_ids=unconstrained_ids, extra=extra)


def unpack_single(XT, ops, energies, converged, rejected, unconstrained_ids) -> ARAPResult:
    """:func:`unpack_result` of one frame held by rows, ``XT (3, 4n)`` (the buffer transposed)."""
    n = len(ops.perm)
    if not np.isfinite(XT).all():
        raise FloatingPointError("ARAP produced non-finite values; check the mesh and handle positions")
    # R[l, a, b] = XT[a, n + b n + l]: one gather each (C-contiguous results)
    R = np.take(XT[:, n:].reshape(3, 3, n).transpose(2, 0, 1), ops.iperm, axis=0)
    extra = {} if rejected is None else {"anderson_rejected": int(rejected[0])}
    return ARAPResult(vertices=np.take(XT[:, :n].T, ops.iperm, axis=0), rotations=R, energies=energies[0].copy(),
                      iterations=energies.shape[1], converged=bool(converged[0]), unconstrained_ids=unconstrained_ids,
                      extra=extra)


def concatenate(parts: list[ARAPResult]) -> ARAPResult:
    """One batch result from the results of consecutive groups of frames."""
    width = max(p.energies.shape[1] for p in parts)
    energies = np.concatenate([np.pad(p.energies, ((0, 0), (0, width - p.energies.shape[1])),
                                      constant_values=np.nan) for p in parts])
    extra = {}
    if "anderson_rejected" in parts[0].extra:
        extra["anderson_rejected"] = np.concatenate([p.extra["anderson_rejected"] for p in parts])
    return ARAPResult(vertices=np.concatenate([p.vertices for p in parts]),
                      rotations=np.concatenate([p.rotations for p in parts]), energies=energies,
                      iterations=np.concatenate([p.iterations for p in parts]),
                      converged=np.concatenate([p.converged for p in parts]),
                      unconstrained_ids=parts[0].unconstrained_ids, extra=extra)


def stack_frames(parts: list[ARAPResult]) -> ARAPResult:
    """One batch result from single-frame results (energies padded with NaN after a frame stopped)."""
    width = max(len(p.energies) for p in parts)
    energies = np.stack([np.pad(p.energies, (0, width - len(p.energies)), constant_values=np.nan) for p in parts])
    extra = {}
    if "anderson_rejected" in parts[0].extra:
        extra["anderson_rejected"] = np.array([p.extra["anderson_rejected"] for p in parts], dtype=np.int64)
    return ARAPResult(vertices=np.stack([p.vertices for p in parts]), rotations=np.stack([p.rotations for p in parts]),
                      energies=energies, iterations=np.array([p.iterations for p in parts]),
                      converged=np.array([p.converged for p in parts]), unconstrained_ids=parts[0].unconstrained_ids,
                      extra=extra)


def check_options(compat, rotation_weights, factorization) -> None:
    if compat not in _COMPAT:
        raise ValueError(f"compat: expected None or 'open3d', got {compat!r}")
    if rotation_weights not in _ROTATION_WEIGHTS:
        raise ValueError(f"rotation_weights: expected one of {_ROTATION_WEIGHTS}, got {rotation_weights!r}")
    if factorization not in FACTORIZATIONS:
        raise ValueError(f"factorization: expected one of {FACTORIZATIONS}, got {factorization!r}")


def check_solve_args(max_iters, tol, anderson, callback):
    if callback is not None and not callable(callback):
        raise ValueError(f"callback: expected a callable or None, got {type(callback).__name__}")
    if isinstance(max_iters, bool) or not isinstance(max_iters, (int, np.integer)) or max_iters < 1:
        raise ValueError(f"max_iters: expected an integer >= 1, got {max_iters!r}")
    tol = float(tol)
    if not np.isfinite(tol) or tol < 0:
        raise ValueError(f"tol: expected a finite number >= 0, got {tol}")
    if isinstance(anderson, bool) or not isinstance(anderson, (int, np.integer)) or anderson < 0:
        raise ValueError(f"anderson: expected an integer >= 0, got {anderson!r}")
    return int(max_iters), tol, int(anderson)
