"""poe: acoustic proprioception for the POE soft robotic finger.

Core subpackages (no optional dependencies): :mod:`poe.finger`, :mod:`poe.data`,
:mod:`poe.audio`, :mod:`poe.arap`, :mod:`poe.eval`, :mod:`poe.models`.
Optional: :mod:`poe.sim` (the digital twin, ``pip install 'poe[sim]'``) and
:mod:`poe.hardware` (the real robot, ``pip install 'poe[hardware]'``).

Subpackages are imported on first attribute access, so ``import poe`` stays cheap.
"""

from __future__ import annotations

import importlib
import logging

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())

_SUBPACKAGES = ("arap", "audio", "config", "data", "eval", "experiments", "finger", "models", "sim", "hardware")


def __getattr__(name: str):
    if name in _SUBPACKAGES:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module 'poe' has no attribute {name!r}")


__all__ = ["__version__", *_SUBPACKAGES]
