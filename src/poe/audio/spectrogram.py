"""Time-averaged power spectrograms (the building block of the acoustic features).

The conventions follow :func:`scipy.signal.spectrogram` (``mode="psd"``), with
librosa-style argument names:

- frames of ``n_fft`` samples every ``hop_length`` samples, no padding
  (``center=False``): ``n_frames = 1 + (samples - n_fft) // hop_length``; trailing
  samples that do not fill a frame are ignored;
- each frame has its mean removed (``detrend=True``, scipy's ``"constant"``), is
  multiplied by a periodic window (default Tukey, shape parameter 0.25, as in the
  paper and scipy's default) and transformed with a real FFT;
- the one-sided power ``|X|^2`` is scaled by ``1 / (sr * sum(w^2))`` (``"density"``,
  units 1/Hz for audio in full-scale units) or ``1 / sum(w)^2`` (``"spectrum"``) and
  doubled in every bin except DC (and Nyquist for even ``n_fft``);
- only the bins with ``fmin <= f <= fmax`` are kept.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.fft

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

#: Window names accepted by the feature config (scipy names).
WINDOWS = ("tukey", "hann", "hamming", "blackman", "boxcar")

# Rows of audio processed at once: the framed copy (0.5 MB) stays in cache; larger chunks were slower.
_MAX_FRAME_ELEMENTS = 1 << 16


def _window_key(window) -> tuple:
    if isinstance(window, str):
        return (window,)
    if isinstance(window, tuple) and window and isinstance(window[0], str):
        return tuple(window)
    raise ValueError(f"window: expected a scipy window name or (name, parameter), got {window!r}")


@functools.lru_cache(maxsize=64)
def _cached_window(key: tuple, n_fft: int) -> np.ndarray:
    import scipy.signal

    spec = key[0] if len(key) == 1 else key
    try:
        win = scipy.signal.get_window(spec, n_fft, fftbins=True)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"window: cannot build window {spec!r}: {exc}") from exc
    win = np.asarray(win, dtype=np.float64)
    win.setflags(write=False)
    return win


def get_window(window, n_fft: int) -> np.ndarray:
    """Periodic window of length ``n_fft`` (cached, read-only).

    Parameters
    ----------
    window : str or tuple or (n_fft,) array
        A scipy window name (``"hann"``), a ``(name, parameter)`` tuple
        (``("tukey", 0.25)``) or the window values themselves.
    n_fft : int

    Returns
    -------
    window : (n_fft,) float64
    """
    if isinstance(window, np.ndarray):
        if window.shape != (n_fft,):
            raise ValueError(f"window: expected shape ({n_fft},), got {window.shape}")
        return window.astype(np.float64, copy=False)
    return _cached_window(_window_key(window), int(n_fft))


def fft_frequencies(sr: float, n_fft: int) -> np.ndarray:
    """Centre frequencies of the real-FFT bins, ``(n_fft // 2 + 1,) float64`` in Hz."""
    return np.arange(n_fft // 2 + 1, dtype=np.float64) * (float(sr) / n_fft)


def band_bins(sr: float, n_fft: int, fmin: float = 0.0, fmax: float | None = None) -> slice:
    """Slice of the real-FFT bins with ``fmin <= f <= fmax`` (``fmax=None``: Nyquist).

    Raises
    ------
    ValueError
        If the band keeps no bin.
    """
    freqs = fft_frequencies(sr, n_fft)
    hi = freqs[-1] if fmax is None else float(fmax)
    tol = 1e-9 * float(sr)  # so that fmax=8000 keeps the 8000.000000000001 Hz bin
    idx = np.flatnonzero((freqs >= float(fmin) - tol) & (freqs <= hi + tol))
    if idx.size == 0:
        raise ValueError(
            f"band [{fmin}, {fmax}] Hz keeps no FFT bin (sr={sr}, n_fft={n_fft}, "
            f"bin spacing {sr / n_fft:.4g} Hz)"
        )
    return slice(int(idx[0]), int(idx[-1]) + 1)


def frame_count(n_samples: int, n_fft: int, hop_length: int) -> int:
    """Number of whole frames, ``1 + (n_samples - n_fft) // hop_length`` (0 if too short)."""
    if n_samples < n_fft:
        return 0
    return 1 + (n_samples - n_fft) // hop_length


def _bin_scale(sr: float, win: np.ndarray, scaling: str, n_fft: int, band: slice) -> np.ndarray:
    """Per-bin factor turning ``|rfft|^2`` into one-sided density/spectrum, (n_kept,)."""
    if scaling == "density":
        base = 1.0 / (float(sr) * float(np.sum(win * win)))
    elif scaling == "spectrum":
        base = 1.0 / float(np.sum(win)) ** 2
    else:
        raise ValueError(f"scaling: expected 'density' or 'spectrum', got {scaling!r}")
    scale = np.full(n_fft // 2 + 1, 2.0 * base)
    scale[0] = base
    if n_fft % 2 == 0:
        scale[-1] = base
    return scale[band]


def _frame_power(frames: np.ndarray, win: np.ndarray, detrend: bool, band: slice) -> np.ndarray:
    """``|rfft(window * (frame - mean))|^2`` of ``(..., n_fft)`` frames, kept bins only."""
    weighted = frames * win
    if detrend:  # w * (f - mean f), computed as w * f - mean(f) * w (real arithmetic is cheap)
        weighted -= frames.mean(axis=-1, keepdims=True) * win
    spec = scipy.fft.rfft(weighted, axis=-1)
    power = spec.real**2
    power += spec.imag**2
    return power[..., band]


def _check_params(n_fft, hop_length) -> tuple[int, int]:
    if isinstance(n_fft, bool) or not isinstance(n_fft, (int, np.integer)) or n_fft < 2:
        raise ValueError(f"n_fft: expected an int >= 2, got {n_fft!r}")
    if hop_length is None:
        hop_length = n_fft // 2
    if isinstance(hop_length, bool) or not isinstance(hop_length, (int, np.integer)) or hop_length < 1:
        raise ValueError(f"hop_length: expected an int >= 1, got {hop_length!r}")
    return int(n_fft), int(hop_length)


def _frames_view(x: np.ndarray, n_fft: int, hop_length: int) -> np.ndarray:
    return np.lib.stride_tricks.sliding_window_view(x, n_fft, axis=-1)[..., ::hop_length, :]


def _as_real(audio, n_fft: int) -> np.ndarray:
    x = np.asarray(audio)
    if x.ndim < 1:
        raise ValueError(f"audio: expected shape (channels, samples), got {x.shape}")
    if x.dtype == np.int16:
        x = x.astype(np.float64) / 32768.0
    elif x.dtype.kind != "f":
        raise ValueError(f"audio: expected int16 or float32/float64 audio, got dtype {x.dtype}")
    x = x.astype(np.float64, copy=False)
    if x.shape[-1] < n_fft:
        raise ValueError(
            f"audio: expected at least n_fft={n_fft} samples (shape (channels, samples)), got {x.shape}"
        )
    if not np.all(np.isfinite(x)):
        raise ValueError("audio: contains NaN or inf")
    return x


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
    audio : (..., samples) float or int16 array
        ``(channels, samples)`` typically; int16 is scaled by 1/32768.
    sr : float
        Sample rate in Hz.
    n_fft : int
        Frame length in samples (default 168: bins 95.2 Hz apart at 16 kHz).
    hop_length : int, optional
        Frame step in samples (default ``n_fft // 2``).
    window : str, tuple or (n_fft,) array
        Default ``("tukey", 0.25)``.
    detrend : bool
        Remove each frame's mean before windowing (default True).
    scaling : {"density", "spectrum"}
        Power spectral density (default) or power spectrum.
    fmin, fmax : float
        Band of bins kept, inclusive (default 0 Hz to Nyquist).

    Returns
    -------
    power : (..., n_freqs, n_frames) float64
    """
    n_fft, hop_length = _check_params(n_fft, hop_length)
    x = _as_real(audio, n_fft)
    win = get_window(window, n_fft)
    band = band_bins(sr, n_fft, fmin, fmax)
    frames = _frames_view(x, n_fft, hop_length)
    power = _frame_power(frames, win, detrend, band) * _bin_scale(sr, win, scaling, n_fft, band)
    return np.swapaxes(power, -1, -2)


def mean_frame_power(
    x: np.ndarray, n_fft: int, hop_length: int, win: np.ndarray, detrend: bool, band: slice
) -> np.ndarray:
    """Unscaled ``|rfft|^2`` averaged over frames, ``(rows, samples)`` -> ``(rows, n_kept)``.

    ``x`` must be a validated float64 array with at least ``n_fft`` samples; rows are
    processed in chunks so that the framed copy stays bounded.
    """
    n_frames = frame_count(x.shape[-1], n_fft, hop_length)
    rows = x.shape[0]
    per_row = max(1, n_frames * n_fft)
    step = max(1, _MAX_FRAME_ELEMENTS // per_row)
    if rows <= step:
        return _frame_power(_frames_view(x, n_fft, hop_length), win, detrend, band).mean(axis=-2)
    out = np.empty((rows, band.stop - band.start))
    for start in range(0, rows, step):
        chunk = x[start : start + step]
        out[start : start + step] = _frame_power(
            _frames_view(chunk, n_fft, hop_length), win, detrend, band
        ).mean(axis=-2)
    return out


def power_to_db(power, amin: float = 1e-20) -> np.ndarray:
    """``10 * log10(max(power, amin))`` (no reference: 0 dB is power 1)."""
    if amin <= 0:
        raise ValueError(f"amin: expected a positive float, got {amin!r}")
    return 10.0 * np.log10(np.maximum(power, amin))


def average_spectrogram(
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
    db: bool = False,
    amin: float = 1e-20,
) -> np.ndarray:
    """Power spectrogram averaged over time, per channel.

    The time average is taken over the (linear) power; with ``db=True`` the average
    is then converted to decibels (:func:`power_to_db`).

    Parameters
    ----------
    audio : (channels, samples) float or int16 array
        Any leading shape works: ``(..., samples)``.
    sr : float
        Sample rate in Hz.
    n_fft, hop_length, window, detrend, scaling, fmin, fmax
        As in :func:`power_spectrogram` (defaults: 168, ``n_fft // 2``,
        ``("tukey", 0.25)``, True, ``"density"``, 0 Hz, Nyquist).
    db : bool
        Return ``10 log10`` of the average power (default False: linear power).
    amin : float
        Floor applied before the logarithm (default 1e-20).

    Returns
    -------
    spectrum : (channels, n_freqs) float64
        ``n_freqs`` is the number of bins in ``[fmin, fmax]``.
    """
    n_fft, hop_length = _check_params(n_fft, hop_length)
    x = _as_real(audio, n_fft)
    win = get_window(window, n_fft)
    band = band_bins(sr, n_fft, fmin, fmax)
    lead = x.shape[:-1]
    flat = x.reshape(-1, x.shape[-1])
    power = mean_frame_power(flat, n_fft, hop_length, win, detrend, band)
    power *= _bin_scale(sr, win, scaling, n_fft, band)
    power = power.reshape(*lead, -1)
    return power_to_db(power, amin) if db else power
