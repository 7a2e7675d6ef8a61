"""The reproducible train/test split of a dataset."""

from __future__ import annotations

import numpy as np

__all__ = ["split_indices", "validation_split"]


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
