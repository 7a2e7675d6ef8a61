"""The one optional-import helper of :mod:`poe.arap`.

``poe.arap`` imports nothing from the rest of poe (it is usable alone in a notebook), so it cannot
use :func:`poe._optional.require_package`; this is its small local equivalent, used for the
reference libraries (open3d, libigl) and the optional CHOLMOD factorisation (scikit-sparse).
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["require"]


def require(module: str, pip_name: str, purpose: str) -> ModuleType:
    """Import and return ``module``, or raise an ImportError naming ``purpose`` and the pip name.

    Parameters
    ----------
    module : str
        Importable module name, e.g. ``"open3d"`` or ``"sksparse.cholmod"``.
    pip_name : str
        The distribution to install (``pip install <pip_name>``).
    purpose : str
        What it is needed for (quoted in the error).
    """
    try:
        return importlib.import_module(module)
    except (ImportError, OSError) as exc:  # OSError: a shared library of the package failed to load
        raise ImportError(
            f"The optional package {module!r} is required for {purpose} but could not be imported "
            f"({exc}). Install it with: pip install {pip_name}"
        ) from exc
