"""Render a point cloud as exactly ``n`` points (Table I scores every method as ``n`` points).

:func:`resample_cloud` keeps the points' coverage: with ``n >= p`` every one of the ``p`` points
is kept and ``n - p`` of them are repeated (drawn with replacement), so a larger ``n`` never
loses a point; with ``n < p``, ``n`` distinct points are drawn without replacement. The result
is in the input order of the kept points followed by the repeats. Seeded, deterministic.
"""

from __future__ import annotations

import numpy as np

from .chamfer import as_cloud

__all__ = ["resample_cloud"]


def resample_cloud(points, n: int, *, seed: int = 0) -> np.ndarray:
    """``points`` (p, 3) rendered as exactly ``n`` points.

    Parameters
    ----------
    points : (p, 3) float
    n : int >= 1
    seed : int

    Returns
    -------
    (n, 3) float64
        ``n < p``: a seeded subset of ``n`` distinct points (kept in input order);
        ``n >= p``: all ``p`` points, then ``n - p`` seeded repeats of them.
    """
    P = as_cloud(points, "points")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n: expected an int >= 1, got {n!r}")
    rng = np.random.default_rng(seed)
    p = len(P)
    if n < p:
        return P[np.sort(rng.choice(p, int(n), replace=False))]
    return np.concatenate([P, P[rng.integers(0, p, int(n) - p)]])
