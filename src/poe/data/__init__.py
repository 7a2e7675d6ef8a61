"""Dataset format v1: one HDF5 file per dataset, written by the twin and the collector.

See ``data/README.md`` for the field-by-field description.
"""

from .layout import FORMAT_VERSION, MIC_STATUS_CODES
from .reader import PoeDataset, open_dataset
from .sample import Sample
from .split import split_indices, trajectory_split, validation_split
from .writer import DatasetWriter


def __getattr__(name):
    if name == "TorchPoeDataset":  # imports torch; keep `import poe.data` light
        from .torch_dataset import TorchPoeDataset

        return TorchPoeDataset
    raise AttributeError(f"module 'poe.data' has no attribute {name!r}")


__all__ = ["FORMAT_VERSION", "MIC_STATUS_CODES", "DatasetWriter", "PoeDataset", "Sample", "TorchPoeDataset", "open_dataset",
           "split_indices", "trajectory_split", "validation_split"]
