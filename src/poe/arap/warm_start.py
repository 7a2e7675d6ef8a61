"""The start of a warm-started frame (:meth:`poe.arap.SmoothedARAP.solve` with ``warm_start=True``).

A stream's frame starts from the previous solution's positions and rotations; after two warm
frames the rotations (as unit quaternions ``q``, one per vertex) are extrapolated in time:

    q_start = normalise(q_last + a (q_last - q_prev))

with ``a`` by ``extrapolation``:

* ``"linear"`` (default): ``a = 1``, constant angular velocity (``2 q_last - q_prev``, the bits of
  the solver before this option);
* ``"damped"``: ``a = clip(<dT, dT_prev> / <dT_prev, dT_prev>, 0, 1)``, where ``dT`` is the handles'
  step into this frame and ``dT_prev`` their step into the last one: the rotations continue as far as
  the handles continue their previous step (``a = 1`` for a constant velocity, 0 when they stop or
  turn back; a jump in another direction is not extrapolated);
* ``"none"``: ``a = 0``, the last rotations.

Measured on a 3-finger gripper's POE-M (docs/gripper.md, "Timings"; ``benchmarks/gripper_stream_lag.py``)
``"damped"`` trails the converged solve less than ``"linear"`` on smooth and on jumping key points.
"""

from __future__ import annotations

import numpy as np

from .polar import quaternions_to_rotations

__all__ = ["EXTRAPOLATIONS", "check_extrapolation", "extrapolation_weight", "warm_rotations"]

EXTRAPOLATIONS = ("linear", "damped", "none")


def check_extrapolation(extrapolation) -> str:
    if extrapolation not in EXTRAPOLATIONS:
        raise ValueError(f"extrapolation: expected one of {list(EXTRAPOLATIONS)}, got {extrapolation!r}")
    return extrapolation


def extrapolation_weight(extrapolation: str, handles: np.ndarray, last: np.ndarray, prev: np.ndarray) -> float:
    """``a`` of the module doc from the handle targets of this frame, the last and the one before,
    each ``(3, k)`` (or any one shape)."""
    if extrapolation == "linear":
        return 1.0
    if extrapolation == "none":
        return 0.0
    d_prev = last - prev
    den = float(np.sum(d_prev * d_prev))
    if den == 0.0:
        return 0.0
    return float(np.clip(np.sum((handles - last) * d_prev) / den, 0.0, 1.0))


def warm_rotations(XT: np.ndarray, q_last: np.ndarray, q_prev: np.ndarray, a: float, n: int) -> np.ndarray:
    """Extrapolate the rotations of the start buffer ``XT (3, 4n)`` (written in place) from the
    quaternions ``q_last``, ``q_prev`` ``(4, n)`` with weight ``a``; returns the start quaternions
    (``q_last``, rotations untouched, for ``a = 0`` or when a vertex's extrapolation degenerates)."""
    if a == 0.0:
        return q_last
    q_prev = q_prev * np.where(np.einsum("an,an->n", q_prev, q_last) < 0, -1.0, 1.0)
    q_ext = 2.0 * q_last - q_prev if a == 1.0 else q_last + a * (q_last - q_prev)
    norm = np.sqrt(np.einsum("an,an->n", q_ext, q_ext))
    if not np.all(norm > 0.5):
        return q_last
    q0 = q_ext / norm
    quaternions_to_rotations(q0, out=XT[:, n:].reshape(3, 3, n))
    return q0
