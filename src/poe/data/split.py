"""The reproducible train/test split of a dataset."""

from __future__ import annotations

import numpy as np

__all__ = ["split_indices", "trajectory_split", "validation_split"]


def split_indices(n: int, test_fraction: float = 0.2, seed: int = 0) -> dict[str, np.ndarray]:
    """Seeded random split of ``n`` samples (80:20 by default, as in the paper).

    Returns
    -------
    dict with ``"train"`` and ``"test"``: sorted (k,) int64 index arrays, disjoint, covering range(n).
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if not 0.0 < test_fraction < 1.0:
        raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction}")
    perm = np.random.default_rng(seed).permutation(n)
    n_test = int(round(n * test_fraction))
    return {"train": np.sort(perm[n_test:]).astype(np.int64), "test": np.sort(perm[:n_test]).astype(np.int64)}


def trajectory_split(trajectory, test_fraction: float = 0.2, seed: int = 0) -> dict[str, np.ndarray]:
    """Seeded split that keeps whole trajectories together (no trajectory in both parts).

    Trajectories are shuffled and moved to the test part until it holds at least
    ``test_fraction`` of the samples.

    Parameters
    ----------
    trajectory : (n,) int
        Trajectory id of each sample (``PoeDataset.trajectory``).

    Returns
    -------
    dict with ``"train"`` and ``"test"``: sorted (k,) int64 index arrays.
    """
    traj = np.asarray(trajectory)
    if traj.ndim != 1:
        raise ValueError(f"trajectory: expected shape (n,), got {traj.shape}")
    if not 0.0 < test_fraction < 1.0:
        raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction}")
    ids, counts = np.unique(traj, return_counts=True)
    if len(ids) < 2:
        raise ValueError(f"trajectory: a trajectory split needs at least 2 trajectories, got {len(ids)}")
    order = np.random.default_rng(seed).permutation(len(ids))
    need = test_fraction * len(traj)
    taken = np.cumsum(counts[order])
    n_test_traj = min(int(np.searchsorted(taken, need) + 1), len(ids) - 1)
    test_ids = ids[order[:n_test_traj]]
    is_test = np.isin(traj, test_ids)
    return {"train": np.flatnonzero(~is_test).astype(np.int64), "test": np.flatnonzero(is_test).astype(np.int64)}


def validation_split(train: np.ndarray, fraction: float = 0.1, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Split training indices into (fit, validation); the test split is never touched.

    Returns
    -------
    fit : (k,) int64, val : (v,) int64, both sorted.
    """
    train = np.asarray(train, dtype=np.int64)
    if not 0.0 <= fraction < 1.0:
        raise ValueError(f"validation fraction must be in [0, 1), got {fraction}")
    perm = np.random.default_rng(seed + 1).permutation(len(train))
    n_val = int(round(len(train) * fraction))
    return np.sort(train[perm[n_val:]]), np.sort(train[perm[:n_val]])
