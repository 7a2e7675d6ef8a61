"""Plane-wave transfer matrices of a lossy 1-D acoustic duct (Webster horn as stepped segments).

Convention ``exp(+j w t)``; each uniform segment of length ``L``, area ``S`` and complex wave
number ``k`` maps the (pressure, volume velocity) at its far end to its near end::

    [p1]   [cos kL        j Z sin kL] [p2]
    [U1] = [j sin kL / Z  cos kL    ] [U2],        Z = rho c / S

Losses are the visco-thermal boundary-layer attenuation of a tube of radius ``a`` (Kirchhoff),
``alpha = sqrt(w / 2) (sqrt(nu) + (gamma - 1) sqrt(kappa)) / (a c)``, scaled by ``loss``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["speed_of_sound", "wavenumber", "duct_pressures", "AIR_DENSITY"]

AIR_DENSITY = 1.2e-9          # kg/mm^3 (1.2 kg/m^3)
_NU = 1.5e-5                  # kinematic viscosity of air, m^2/s
_KAPPA = 2.2e-5               # thermal diffusivity, m^2/s
_GAMMA = 1.4


def speed_of_sound(temperature_c: float) -> float:
    """Speed of sound in air (m/s) at ``temperature_c`` degrees Celsius."""
    return 331.3 * float(np.sqrt(1.0 + temperature_c / 273.15))


def wavenumber(freqs: np.ndarray, c: float, radius_mm: np.ndarray, loss: float = 1.0) -> np.ndarray:
    """Complex wave numbers (1/mm), shape (segments, f), for frequencies ``freqs`` (f,) in Hz.

    ``c`` in m/s, ``radius_mm`` (segments,) the equivalent tube radius.
    """
    w = 2 * np.pi * np.asarray(freqs, dtype=float)[None, :]
    a = np.maximum(np.asarray(radius_mm, dtype=float)[:, None], 1e-3) * 1e-3   # m
    alpha = loss * np.sqrt(w / 2) * (np.sqrt(_NU) + (_GAMMA - 1) * np.sqrt(_KAPPA)) / (a * c)  # Np/m
    return (w / c - 1j * alpha) * 1e-3


def duct_pressures(lengths: np.ndarray, areas: np.ndarray, freqs: np.ndarray, c: float, loss: float = 1.0,
                   far_end: str = "closed") -> np.ndarray:
    """Pressure at each station of a stepped duct driven by a unit volume velocity at station 0.

    Parameters
    ----------
    lengths : (s,) float
        Segment lengths (mm); segment ``i`` joins station ``i`` and ``i + 1``.
    areas : (s,) float
        Segment cross-section areas (mm^2).
    freqs : (f,) float
        Hz (f > 0).
    c : float
        Speed of sound (m/s).
    loss : float
        Multiplier of the boundary-layer attenuation (wall compliance and damping of silicone).
    far_end : {"closed", "open"}
        Rigid end (U = 0) or pressure release (p = 0) at the last station.

    Returns
    -------
    (s + 1, f) complex128
        ``p_i / U_0`` (Pa s/mm^3 up to the constant air density) at stations 0..s.
    """
    lengths = np.asarray(lengths, dtype=float)
    areas = np.asarray(areas, dtype=float)
    if lengths.ndim != 1 or areas.shape != lengths.shape:
        raise ValueError(f"lengths, areas: expected equal shapes (s,), got {lengths.shape} and {areas.shape}")
    if far_end not in ("closed", "open"):
        raise ValueError(f"far_end must be 'closed' or 'open', got {far_end!r}")
    freqs = np.asarray(freqs, dtype=float)
    k = wavenumber(freqs, c, np.sqrt(areas / np.pi), loss)      # (s, f)
    Z = (AIR_DENSITY * c * 1e3) / areas[:, None]                # rho c / S in consistent mm units
    kl = k * lengths[:, None]
    cos, sin = np.cos(kl), np.sin(kl)
    n_st = len(lengths) + 1
    p = np.empty((n_st, len(freqs)), dtype=np.complex128)
    U = np.empty_like(p)
    if far_end == "closed":
        p[-1], U[-1] = 1.0, 0.0
    else:
        p[-1], U[-1] = 0.0, 1.0
    for i in range(len(lengths) - 1, -1, -1):
        p[i] = cos[i] * p[i + 1] + 1j * Z[i] * sin[i] * U[i + 1]
        U[i] = 1j * sin[i] / Z[i] * p[i + 1] + cos[i] * U[i + 1]
    U0 = U[0]
    U0 = np.where(np.abs(U0) < 1e-300, 1e-300, U0)
    return p / U0[None, :]
