"""Excitation schemes of several speakers at once, and how each finger keeps only its own.

A gripper's fingers each play their own speaker into their own cavity, and every microphone also
hears the other speakers (cross-talk, docs/gripper.md). The scheme decides what the N speakers
play (each drive has unit rms while it plays):

- ``"same"``: one white noise on every speaker (the naive case: nothing tells the sources apart);
- ``"independent"``: an independent white noise per speaker (finger i's is exactly the single
  finger's drive); separated by the transfer features ``H1 = S_xy / S_xx`` against the finger's
  own loopback reference: noise uncorrelated with the own drive averages out of ``S_xy``;
- ``"bands"``: finger i's noise band-limited to the i-th of N equal bands of ``band`` Hz;
  separated by keeping only that band's bins (:func:`finger_band` -> ``features.fmin/fmax``);
- ``"slots"``: finger i plays only in the i-th of N equal time slots of every clip period;
  separated by gating the recording and the reference to that slot minus a guard
  (:func:`slot_gate`, :func:`gate_slot`);
- ``"mls"``: one maximum-length sequence (``scipy.signal.max_len_seq``), +-1, cyclically shifted
  by ``i * period / N`` per finger: the circular cross-correlation of two shifts is ``-1/period``
  at lags below the shift, so the drives are nearly uncorrelated; separated like ``independent``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from ..validation import check_choice, check_int, check_range

__all__ = ["SCHEMES", "ExcitationConfig", "drives", "finger_band", "slot_gate", "gate_slot", "band_limited",
           "separation_overrides"]

SCHEMES = ("same", "independent", "bands", "slots", "mls")


@dataclass
class ExcitationConfig:
    """What the N speakers of a gripper play (``scheme``, see the module doc).

    Attributes
    ----------
    scheme : {"same", "independent", "bands", "slots", "mls"}
    band : (float, float)
        Hz, the range split into N bands (``bands``).
    slot_guard : int
        Samples left out at the start of a slot (``slots``): the previous slot's response and the
        codec latency (64 samples) ring into it.
    mls_bits : int
        Order of the maximum-length sequence (period ``2**bits - 1`` samples, ``mls``).
    """

    scheme: Literal["same", "independent", "bands", "slots", "mls"] = "independent"
    band: tuple[float, float] = (50.0, 7200.0)
    slot_guard: int = 160
    mls_bits: int = 14

    def __post_init__(self) -> None:
        check_choice("ExcitationConfig.scheme", self.scheme, SCHEMES)
        check_range("ExcitationConfig.band", self.band)
        check_int("ExcitationConfig.slot_guard", self.slot_guard, minimum=0)
        check_int("ExcitationConfig.mls_bits", self.mls_bits, minimum=4, maximum=20)


def finger_band(band: tuple[float, float], finger: int, n_fingers: int) -> tuple[float, float]:
    """Band (lo, hi) Hz of ``finger`` (0-based): the ``finger``-th of ``n_fingers`` equal parts of ``band``."""
    edges = np.linspace(float(band[0]), float(band[1]), int(n_fingers) + 1)
    return float(edges[finger]), float(edges[finger + 1])


def band_limited(x: np.ndarray, sr: int, lo: float, hi: float) -> np.ndarray:
    """``x`` (n,) with every FFT bin outside [lo, hi) Hz zeroed, rescaled to unit rms."""
    X = np.fft.rfft(x)
    f = np.fft.rfftfreq(len(x), 1.0 / sr)
    X[(f < lo) | (f >= hi)] = 0.0
    y = np.fft.irfft(X, n=len(x))
    return y / max(float(np.sqrt(np.mean(y**2))), 1e-12)


def slot_gate(n: int, period: int, finger: int, n_fingers: int, *, end_phase: int = 0, guard: int = 0) -> np.ndarray:
    """(n,) bool: where ``finger`` plays (guard 0) or is kept (guard > 0) in slots of ``period`` samples.

    Sample ``k`` has phase ``(k - n + end_phase) mod period`` (``end_phase = 0``: the last
    ``period`` samples are one whole period starting at phase 0); the finger's slot is phases
    ``[finger * period / N + guard, (finger + 1) * period / N)``.
    """
    phase = (np.arange(n) - n + int(end_phase)) % int(period)
    lo = (finger * period) // n_fingers
    hi = ((finger + 1) * period) // n_fingers
    return (phase >= lo + guard) & (phase < hi)


def gate_slot(audio: np.ndarray, period: int, finger: int, n_fingers: int, guard: int) -> np.ndarray:
    """``audio`` (..., n) with everything outside the finger's slot (after ``guard``) set to 0, same dtype.

    A clip (n = period) or a background (any n, the same slot pattern counted from its end, so
    a background recorded with the slot drive aligned to its end is gated the same way).
    """
    a = np.asarray(audio)
    keep = slot_gate(a.shape[-1], period, finger, n_fingers, guard=guard)
    return np.where(keep, a, np.zeros((), a.dtype)).astype(a.dtype)


def drives(cfg: ExcitationConfig, n_fingers: int, n: int, sr: int, rngs: list, *, period: int,
           white=None) -> np.ndarray:
    """The N speakers' drives (N, n) float64 of one recording.

    Parameters
    ----------
    rngs : list of N numpy Generators
        Each finger's excitation stream (``same`` and ``mls`` draw only from the first).
    period : int
        Clip length in samples: the slot period (the last ``period`` samples are one clip).
    white : callable, optional
        ``white(n, rng)`` -> (n,) unit-rms noise (default ``rng.standard_normal``); the twin passes
        its :meth:`~poe.sim.acoustics.AcousticModel.excitation` so that ``independent`` gives each
        finger exactly the single finger's drive.
    """
    white = white or (lambda k, rng: rng.standard_normal(k))
    N, s = int(n_fingers), cfg.scheme
    if len(rngs) != N:
        raise ValueError(f"rngs: expected {N} generators (one per finger), got {len(rngs)}")
    if s == "same":
        return np.repeat(white(n, rngs[0])[None, :], N, axis=0)
    if s == "mls":
        from scipy.signal import max_len_seq

        seq = 2.0 * max_len_seq(cfg.mls_bits)[0] - 1.0
        L = len(seq)
        start = int(rngs[0].integers(L))
        idx = (start + np.arange(n))[None, :] + (np.arange(N) * (L // N))[:, None]
        return seq[idx % L]
    out = np.stack([white(n, rngs[i]) for i in range(N)])
    if s == "bands":
        out = np.stack([band_limited(out[i], sr, *finger_band(cfg.band, i, N)) for i in range(N)])
    elif s == "slots":
        out = np.stack([np.where(slot_gate(n, period, i, N), out[i], 0.0) for i in range(N)])
    return out


def separation_overrides(cfg: ExcitationConfig, finger: int, n_fingers: int) -> list[str]:
    """Feature-config overrides that keep finger ``finger``'s own speaker: its band for ``bands``
    (``features.fmin`` / ``features.fmax``), nothing otherwise (slots gate the audio, :func:`gate_slot`)."""
    if cfg.scheme != "bands":
        return []
    lo, hi = finger_band(cfg.band, finger, n_fingers)
    return [f"features.fmin={lo}", f"features.fmax={hi}"]
