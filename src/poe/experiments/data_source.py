"""Resolve an experiment's dataset: an existing file, or the twin's (simulated on demand, cached)."""

from __future__ import annotations

import logging
from pathlib import Path

from .config import DataSource

logger = logging.getLogger(__name__)

__all__ = ["resolve_dataset"]


def resolve_dataset(source: DataSource, *, progress: bool = True) -> Path:
    """Path of the format-v1 file described by ``source``.

    With ``source.path`` the file must exist; otherwise the twin config ``source.sim_config``
    (plus ``sim_overrides``) is simulated, or its cached file reused.
    """
    if source.path:
        path = Path(source.path)
        if not path.is_file():
            raise FileNotFoundError(f"data.path: dataset not found: {path}")
        return path
    from ..config import load_config
    from ..sim import SimConfig, simulate

    cfg = load_config(SimConfig, source.sim_config, source.sim_overrides)
    logger.info("dataset: twin config %s %s", source.sim_config, " ".join(source.sim_overrides))
    return Path(simulate(cfg, workers=source.workers, progress=progress))
