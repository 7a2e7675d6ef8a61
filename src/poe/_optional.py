"""Lazy imports of optional dependencies with install hints.

Heavy or system-library packages (open3d, sounddevice, dynamixel-sdk, gmsh, ray)
are imported only inside the functions that need them, through :func:`require_package`.
"""

from __future__ import annotations

import importlib
from types import ModuleType

# module name -> (pip distribution, poe extra, Debian package needed at run time or None)
KNOWN_PACKAGES: dict[str, tuple[str, str, str | None]] = {
    "open3d": ("open3d", "sim", "libusb-1.0-0"),
    "sounddevice": ("sounddevice", "hardware", "libportaudio2"),
    "dynamixel_sdk": ("dynamixel-sdk", "hardware", None),
    "serial": ("pyserial", "hardware", None),
    "gmsh": ("gmsh", "sim", "libglu1-mesa libxcursor1 libxinerama1 libxft2"),
    "ray": ("ray", "ray", None),
    "igl": ("libigl", "bench", None),
    "felupe": ("felupe", "fem-check", None),
}


def install_hint(module: str, extra: str | None = None) -> str:
    """Return a human-readable install hint for ``module``."""
    dist, default_extra, deb = KNOWN_PACKAGES.get(module, (module, None, None))
    extra = extra or default_extra
    hint = f"pip install {dist!r}"
    if extra:
        hint = f"pip install 'poe[{extra}]' (or {hint})"
    if deb:
        hint += f"; it also needs the Debian package(s) {deb} (apt-get install {deb})"
    return hint


def require_package(module: str, *, extra: str | None = None, purpose: str | None = None) -> ModuleType:
    """Import and return ``module``, or raise an ImportError that says how to install it.

    Parameters
    ----------
    module : str
        Importable module name, e.g. ``"open3d"``.
    extra : str, optional
        The poe extra that provides it (defaults to the known one).
    purpose : str, optional
        What the package is needed for, quoted in the error.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:  # also OSError-like failures of shared libraries surface here
        what = f" for {purpose}" if purpose else ""
        raise ImportError(
            f"The optional package {module!r} is required{what} but could not be imported ({exc}). "
            f"Install it with: {install_hint(module, extra)}"
        ) from exc
    except OSError as exc:  # a missing shared library (libportaudio2, libusb-1.0-0)
        what = f" for {purpose}" if purpose else ""
        raise ImportError(
            f"The optional package {module!r} is installed but failed to load{what} ({exc}). "
            f"Install it with: {install_hint(module, extra)}"
        ) from exc
