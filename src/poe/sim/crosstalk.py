"""Cross-talk between the fingers of a gripper: every microphone hears every speaker.

Finger i's microphone m hears its own speaker through the single-finger model
(:class:`poe.sim.acoustics.AcousticModel`) plus, for every other finger j (docs/gripper.md):

(a) **airborne**: the pressure in finger j's wall (the mean of its own device-free transfer
    functions, i.e. the sound at its microphones' depth) crosses the rest of j's wall
    (``exp(-wall_loss * h_j * sqrt(f/kHz))``, ``h_j`` j's mean half thickness), spreads from j's
    cavity centre as a compact source of radius ``a`` (j's outer radius at the mean microphone
    height): ``a / r`` (spherical spreading, ``r >= a``) with the delay ``r / c``, then crosses
    half of finger i's wall at the microphone (the same wall loss as the own path);
(b) **structure-borne** through the palm: j's structure path at its base crosses the finger-palm
    interface, spreads over the palm plate (cylindrically, ``sqrt(b / d)``, ``b`` the base radius,
    ``d`` the distance of the two bases), crosses the palm-finger interface of i and runs up i's
    wall to the microphone as i's own structure path does. Each interface transmits the amplitude
    ``sqrt(tau)``, ``tau = 4 Z1 Z2 / (Z1 + Z2)^2`` (normal incidence, characteristic impedances
    ``Z = rho c`` of silicone and the palm).

Both are linear in j's drive, so the recording is the sum of N renders (superposition, tested);
``CrossTalkConfig.enabled = False`` leaves each finger exactly the single finger (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..finger.gripper import MountingPose
from ..validation import check_fields, number
from .acoustics import AcousticModel, adc_response, speaker_volume_velocity
from .duct import speed_of_sound

__all__ = ["CrossTalkConfig", "interface_transmission", "airborne_path", "cross_impulse_responses"]


@dataclass
class CrossTalkConfig:
    """Levels of the cross-talk paths (docs/gripper.md argues the defaults).

    Attributes
    ----------
    enabled : bool
        False: no cross-talk (each finger hears only its own speaker).
    airborne_level : float
        Multiplies the airborne path (1: as derived; radiation efficiency of the wall taken as 1).
    structure_level : float
        Multiplies the palm path (1: as derived).
    finger_density : float
        kg/m^3, Dragon Skin 20 (1.08 g/cm^3, Smooth-On datasheet); with ``AcousticsConfig.structure_speed``
        it gives the silicone's impedance.
    palm_density, palm_speed : float
        kg/m^3 and m/s of the palm: printed PLA (1.24 g/cm^3; longitudinal speed ~2,200 m/s).
    """

    enabled: bool = True
    airborne_level: float = number(1.0, strict=False)
    structure_level: float = number(1.0, strict=False)
    finger_density: float = number(1080.0)
    palm_density: float = number(1240.0)
    palm_speed: float = number(2200.0)

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise TypeError(f"CrossTalkConfig.enabled: expected a bool, got {self.enabled!r}")
        check_fields(self, "CrossTalkConfig")


def interface_transmission(z1: float, z2: float) -> float:
    """Amplitude transmission ``sqrt(4 z1 z2 / (z1 + z2)^2)`` of a normal-incidence interface."""
    return float(np.sqrt(4.0 * z1 * z2 / (z1 + z2) ** 2))


def airborne_path(freqs: np.ndarray, source: np.ndarray, radius: float, receivers: np.ndarray, c: float) -> np.ndarray:
    """Spreading and delay (k, f) complex from a compact source of ``radius`` at ``source`` (3,)
    to ``receivers`` (k, 3) (mm): ``(a / r) exp(-2 pi i f r / c)``, ``r`` clipped at ``a``."""
    r = np.maximum(np.linalg.norm(np.asarray(receivers, float) - np.asarray(source, float), axis=1), radius)
    f = np.asarray(freqs, dtype=float)
    return (radius / r)[:, None] * np.exp(-2j * np.pi * f[None, :] * (r[:, None] * 1e-3) / c)


def _wall(cfg, half: np.ndarray, fk: np.ndarray) -> np.ndarray:
    return np.exp(-cfg.wall_loss * np.asarray(half)[..., None] * np.sqrt(fk))


def cross_impulse_responses(models: list[AcousticModel], poses: list[MountingPose], vertices: list[np.ndarray],
                            cross: CrossTalkConfig, *, temperatures: list[float], contacts: list[tuple],
                            device: bool = True) -> dict[tuple[int, int], np.ndarray]:
    """Impulse responses (n_mics, ir_length) from speaker j to finger i's microphones, keyed ``(i, j)``, i != j.

    Parameters
    ----------
    models : N AcousticModel (same AcousticsConfig)
    poses : N MountingPose
    vertices : N (n, 3) deformed rest-mesh vertices (finger frames)
    temperatures : N float (deg C)
    contacts : N ``(contact_point or None, contact_depth)``
    device : bool
        Apply the receiving microphones' gain / response scatter.
    """
    cfg = models[0].config
    n = int(cfg.ir_length)
    f_true = np.fft.rfftfreq(n, 1 / cfg.sr)
    f = np.maximum(f_true, 1.0)
    fk = f[None, :] / 1000.0
    N = len(models)
    geo = [m.geometry(v) for m, v in zip(models, vertices)]
    src = []
    for j in range(N):   # the pressure in j's wall, the airborne source
        cp, depth = contacts[j]
        H = models[j].transfer(vertices[j], f_true, temperature=temperatures[j], contact_point=cp,
                               contact_depth=depth, device=False)
        fc = models[j].finger
        a = float(np.mean(fc.outer_radius(np.asarray(fc.config.mic_heights))))
        centre = poses[j].to_palm(geo[j]["centres"][:-1].mean(axis=0))
        src.append((H.mean(axis=0) * _wall(cfg, 0.5 * geo[j]["thickness"].mean(), fk)[0], centre, a))
    z_f = cross.finger_density * cfg.structure_speed
    tau = interface_transmission(z_f, cross.palm_density * cross.palm_speed) ** 2
    base_r = float(models[0].finger.config.base_radius)
    chain = speaker_volume_velocity(f_true, cfg.speaker_f0, cfg.speaker_q) * adc_response(f_true, cfg)
    out = {}
    for i in range(N):
        g, am = geo[i], models[i]
        mics = poses[i].to_palm(g["mic_outer"])
        c = speed_of_sound(cfg.temperature if temperatures[i] is None else temperatures[i])
        rcv_wall = _wall(cfg, 0.5 * g["thickness"], fk)
        s = g["path"][:, None]
        own_struct = cfg.structure_level * am._duct_ref * np.exp(-cfg.structure_loss * s * fk) \
            * (am.rest_geometry["path"][:, None] / s) * np.exp(-2j * np.pi * f[None, :] * (s * 1e-3) / cfg.structure_speed)
        dev = am.device_gain(f_true) if device else 1.0
        for j in range(N):
            if j == i:
                continue
            S, centre, a = src[j]
            H = cross.airborne_level * S[None, :] * airborne_path(f, centre, a, mics, c) * rcv_wall
            d = float(np.linalg.norm(poses[i].translation - poses[j].translation))
            palm = cross.structure_level * tau * np.sqrt(base_r / max(d, base_r)) \
                * np.exp(-2j * np.pi * f * (d * 1e-3) / cross.palm_speed)
            H = H + own_struct * palm[None, :] * chain[None, :] * am._scale
            h = np.fft.irfft(H * dev, n=n, axis=1)
            out[(i, j)] = np.roll(h, int(cfg.adc_latency), axis=1)
    return out
