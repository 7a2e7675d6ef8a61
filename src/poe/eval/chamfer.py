"""Chamfer-type distances between point clouds (numpy + scipy ``cKDTree``).

All distances are Euclidean and in the units of the input (mm in poe).  Names say
which way they look:

- :func:`nearest_distances` ``(source, target)``: per source point, distance to the
  nearest target point;
- :func:`unidirectional_chamfer` ``(observed, predicted)``: the paper's
  ``d_UCD(S, T) = 1/|S| sum_{p in S} min_{q in T} ||p - q||`` with S the observed
  (partial) cloud and T the predicted shape; ``squared=True`` averages squared distances;
- :func:`bidirectional_chamfer` ``(a, b)``: ``UCD(a, b) + UCD(b, a)`` (the sum, as
  pytorch3d's ``chamfer_distance``; ``squared=False`` by default here);
- :func:`max_nearest_distance` ``(source, target)``: the directed Hausdorff distance;
- :func:`hausdorff` ``(a, b)``: the symmetric Hausdorff distance.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "as_cloud",
    "nearest_distances",
    "unidirectional_chamfer",
    "bidirectional_chamfer",
    "max_nearest_distance",
    "hausdorff",
]


def as_cloud(points, name: str = "points") -> np.ndarray:
    """Validate a point cloud and return it as ``(n, 3) float64``.

    Raises
    ------
    ValueError
        Unless ``points`` has shape ``(n, 3)`` with ``n >= 1`` and only finite values.
    """
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: expected shape (n, 3) float array, got {type(points).__name__}") from exc
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (n, 3), got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name}: expected shape (n, 3) with n >= 1, got an empty cloud {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite coordinates of shape (n, 3), got NaN or inf")
    return arr


def nearest_distances(source, target, *, workers: int = 1) -> np.ndarray:
    """Distance from every source point to its nearest target point.

    Parameters
    ----------
    source : (n, 3) float
    target : (m, 3) float
    workers : int
        Threads for the KD-tree query (``-1``: all cores).

    Returns
    -------
    distances : (n,) float64
    """
    src = as_cloud(source, "source")
    tgt = as_cloud(target, "target")
    dist, _ = cKDTree(tgt).query(src, k=1, workers=workers)
    return np.asarray(dist, dtype=np.float64)


def unidirectional_chamfer(observed, predicted, *, squared: bool = False) -> float:
    """Mean distance from the observed points to the nearest predicted point.

    Parameters
    ----------
    observed : (n, 3) float
        The measured (partial) cloud S.
    predicted : (m, 3) float
        The predicted shape T (points or mesh vertices).
    squared : bool
        Average squared distances instead (default False: the paper's d_UCD, in mm).

    Returns
    -------
    distance : float
    """
    d = nearest_distances(as_cloud(observed, "observed"), as_cloud(predicted, "predicted"))
    return float(np.mean(d * d) if squared else np.mean(d))


def bidirectional_chamfer(a, b, *, squared: bool = False) -> float:
    """``unidirectional_chamfer(a, b) + unidirectional_chamfer(b, a)``.

    Parameters
    ----------
    a : (n, 3) float
    b : (m, 3) float
    squared : bool
        Average squared distances in both directions (pytorch3d's default loss).

    Returns
    -------
    distance : float
    """
    a = as_cloud(a, "a")
    b = as_cloud(b, "b")
    dab = nearest_distances(a, b)
    dba = nearest_distances(b, a)
    if squared:
        return float(np.mean(dab * dab) + np.mean(dba * dba))
    return float(np.mean(dab) + np.mean(dba))


def max_nearest_distance(source, target) -> float:
    """Directed Hausdorff distance: ``max over source of the nearest-target distance``.

    Parameters
    ----------
    source : (n, 3) float
    target : (m, 3) float
    """
    return float(np.max(nearest_distances(source, target)))


def hausdorff(a, b) -> float:
    """Symmetric Hausdorff distance ``max(max_nearest_distance(a, b), max_nearest_distance(b, a))``."""
    a = as_cloud(a, "a")
    b = as_cloud(b, "b")
    return max(max_nearest_distance(a, b), max_nearest_distance(b, a))
