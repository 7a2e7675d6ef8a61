"""Logging set-up shared by the command-line entry points."""

from __future__ import annotations

import logging


def setup_logging(verbose: int = 0) -> None:
    """Configure the root logger for a CLI run (INFO by default, DEBUG with ``-v``)."""
    level = logging.DEBUG if verbose > 0 else logging.INFO
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    for noisy in ("matplotlib", "PIL", "h5py"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
