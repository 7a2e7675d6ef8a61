"""Small real twin datasets for the test suites of other packages (models, eval, cli).

>>> from poe.sim.testing import tiny_dataset   # doctest: +SKIP
>>> path = tiny_dataset(tmp_path)  # doctest: +SKIP
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

from ..config import config_from_dict
from .config import SimConfig

__all__ = ["tiny_config", "tiny_dataset"]


def tiny_config(**overrides) -> SimConfig:
    """The config of ``configs/sim/tiny.yaml`` (60 samples in 4 trajectories), with top-level overrides."""
    data = {"name": "tiny", "seed": 0, "n_samples": 60, "trajectories_per_shard": 1,
            "trajectory": {"samples_per_trajectory": 15}, "camera": {"n_points": 800}}
    data.update(overrides)
    return config_from_dict(SimConfig, data)


@functools.lru_cache(maxsize=8)
def _build(directory: str, n_samples: int, seed: int, workers: int) -> Path:
    from .generate import default_output_path, simulate

    cfg = tiny_config(n_samples=n_samples, seed=seed)
    return simulate(cfg, out_path=default_output_path(cfg, directory), workers=workers, progress=False)


def tiny_dataset(tmp_dir, n_samples: int = 60, seed: int = 0, workers: int | None = None) -> Path:
    """Path of a small real twin dataset under ``tmp_dir`` (built once, then reused).

    Parameters
    ----------
    tmp_dir : path
        Folder for the file (e.g. a session-scoped ``tmp_path_factory.mktemp("sim")``).
    n_samples : int
    seed : int
    workers : int, optional
        Default: up to 2 processes.
    """
    workers = min(2, os.cpu_count() or 1) if workers is None else workers
    return _build(str(Path(tmp_dir)), int(n_samples), int(seed), int(workers))
