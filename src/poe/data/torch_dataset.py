"""A torch ``Dataset`` over a format-v1 file, opened lazily in each worker."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["TorchPoeDataset"]


def _torch_dataset_base():
    from torch.utils.data import Dataset

    return Dataset


class TorchPoeDataset(_torch_dataset_base()):
    """Items ``{"index", "audio", "servo_positions", "keypoints", "keypoint_visible", "cloud"}``.

    The HDF5 file is opened on first access in each process (so ``DataLoader`` workers
    each get their own handle). ``transform`` maps the item dict to whatever the model needs.

    Parameters
    ----------
    path : str or Path
    indices : (k,) int, optional
        Subset of samples (e.g. ``ds.split["train"]``); all by default.
    transform : callable, optional
    """

    def __init__(self, path, indices=None, transform=None):
        from .reader import PoeDataset

        self.path = Path(path)
        with PoeDataset(self.path) as ds:  # validate once, eagerly
            n = len(ds)
        self.indices = np.arange(n) if indices is None else np.asarray(indices, dtype=np.int64)
        if self.indices.size and (self.indices.min() < 0 or self.indices.max() >= n):
            raise ValueError(f"indices: expected values in [0, {n}), got [{self.indices.min()}, {self.indices.max()}]")
        self.transform = transform
        self._ds = None

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, k: int) -> dict:
        if self._ds is None:
            from .reader import PoeDataset

            self._ds = PoeDataset(self.path)
        i = int(self.indices[k])
        ds = self._ds
        item = {
            "index": i,
            "audio": ds.audio(i),
            "servo_positions": ds.servo_positions[i],
            "keypoints": ds.keypoints[i],
            "keypoint_visible": ds.keypoint_visible[i],
            "cloud": ds.cloud(i),
        }
        return self.transform(item) if self.transform is not None else item

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_ds"] = None  # h5py handles do not cross process boundaries
        return state
