"""Framed and time-averaged power spectrograms (functions over :class:`SpectralFrontEnd`).

:func:`average_spectrogram` and :func:`power_spectrogram` build a
:class:`~poe.audio.SpectralFrontEnd` from their arguments, validate the audio with
:func:`~poe.audio.as_float_audio` (the same rule as the features: int16, or finite float in
[-1, 1]) and return its result; the conventions (``scipy.signal.spectrogram``, ``mode="psd"``)
are listed in :mod:`poe.audio.frontend`.

Bins: with the default ``fmin=0`` every real-FFT bin is kept, **DC included**, so the
documented call ``average_spectrogram(x, 16000)`` (``n_fft=168``) returns ``n_fft // 2 + 1 = 85``
bins per channel (0, 95.2, ..., 8000 Hz).  The feature vector (:class:`~poe.audio.FeatureConfig`,
``fmin=50``) drops the DC bin, which after the per-frame mean removal holds only window leakage: **84** bins per
microphone, 504 values for six microphones; ``average_spectrogram(x, 16000, fmin=50)`` gives
those 84.
"""

from __future__ import annotations

import warnings

import numpy as np

from .frontend import WINDOWS, SpectralFrontEnd, band_bins, fft_frequencies, frame_count, get_window
from .validation import as_float_audio

__all__ = [
    "WINDOWS",
    "average_spectrogram",
    "power_spectrogram",
    "power_to_db",
    "fft_frequencies",
    "band_bins",
    "get_window",
    "frame_count",
]


def _front_end_and_audio(audio, sr, kwargs) -> tuple[SpectralFrontEnd, np.ndarray]:
    fe = SpectralFrontEnd(sr, **kwargs)
    return fe, as_float_audio(audio, "audio", ndim=None, min_samples=fe.n_fft)


def power_spectrogram(
    audio,
    sr: float,
    *,
    n_fft: int = 168,
    hop_length: int | None = None,
    window=("tukey", 0.25),
    detrend: bool = True,
    scaling: str = "density",
    fmin: float = 0.0,
    fmax: float | None = None,
) -> np.ndarray:
    """One-sided power spectrogram (``scipy.signal.spectrogram`` conventions).

    Parameters
    ----------
    audio : (..., samples) int16 or float array in [-1, 1]
        ``(channels, samples)`` typically; int16 is scaled by 1/32768.
    sr : float
        Sample rate in Hz.
    n_fft, hop_length, window, detrend, scaling, fmin, fmax
        As in :class:`SpectralFrontEnd` (defaults: 168 samples, ``n_fft // 2``, ``("tukey", 0.25)``,
        True, ``"density"``, 0 Hz to Nyquist: ``n_fft // 2 + 1`` bins, DC included).

    Returns
    -------
    power : (..., n_freqs, n_frames) float64
    """
    fe, x = _front_end_and_audio(audio, sr, dict(n_fft=n_fft, hop_length=hop_length, window=window, detrend=detrend,
                                                 scaling=scaling, fmin=fmin, fmax=fmax))
    return fe.spectrogram(x)


def power_to_db(power, amin: float = 1e-20) -> np.ndarray:
    """``10 * log10(max(power, amin))`` (no reference: 0 dB is power 1)."""
    if amin <= 0:
        raise ValueError(f"amin: expected a positive float, got {amin!r}")
    return 10.0 * np.log10(np.maximum(power, amin))


def average_spectrogram(audio, sr: float, *, db: bool = False, amin: float = 1e-20, **front_end) -> np.ndarray:
    """Power spectrogram averaged over time, per channel.

    The time average is taken over the (linear) power; with ``db=True`` the average
    is then converted to decibels (:func:`power_to_db`).

    Parameters
    ----------
    audio : (channels, samples) int16 or float array in [-1, 1]
        Any leading shape works: ``(..., samples)``.
    sr : float
        Sample rate in Hz.
    db : bool
        Return ``10 log10`` of the average power (default False: linear power).
    amin : float
        Floor applied before the logarithm (default 1e-20).
    **front_end
        Keywords of :class:`SpectralFrontEnd` and :func:`power_spectrogram`: ``n_fft`` (168),
        ``hop_length`` (``n_fft // 2``), ``window`` (``("tukey", 0.25)``), ``detrend`` (True),
        ``scaling`` (``"density"``), ``fmin`` (0 Hz), ``fmax`` (None: Nyquist).

    Returns
    -------
    spectrum : (channels, n_freqs) float64
        ``n_freqs`` is the number of bins in ``[fmin, fmax]``: 85 with the defaults at
        ``n_fft=168`` (DC to Nyquist), 84 with ``fmin=50`` as the features use (no DC bin).

    Examples
    --------
    >>> average_spectrogram(clip, 16000).shape            # clip (6, 4000)
    (6, 85)
    >>> average_spectrogram(clip, 16000, fmin=50).shape   # the feature band
    (6, 84)
    """
    fe, x = _front_end_and_audio(audio, sr, front_end)
    power = fe.mean_power(x)
    return power_to_db(power, amin) if db else power


def mean_frame_power(
    x: np.ndarray, n_fft: int, hop_length: int, win: np.ndarray, detrend: bool, band: slice
) -> np.ndarray:
    """Deprecated: unscaled ``|rfft|^2`` averaged over frames; use :class:`SpectralFrontEnd`.

    ``(rows, samples)`` validated float64 -> ``(rows, n_kept)``.
    """
    warnings.warn("poe.audio.spectrogram.mean_frame_power is deprecated; use "
                  "SpectralFrontEnd(...).frame_power(x).mean(axis=-2) or .mean_power(x)",
                  DeprecationWarning, stacklevel=2)
    fe = SpectralFrontEnd(1.0, n_fft=n_fft, hop_length=hop_length, window=win, detrend=detrend)
    fe.band = band
    return fe.frame_power(x).mean(axis=-2)
