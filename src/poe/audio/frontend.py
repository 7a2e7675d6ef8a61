"""The spectral front end: window, band, scaling and frame power, in one object.

:class:`SpectralFrontEnd` is the one place where audio becomes time-averaged power spectra.
:func:`~poe.audio.average_spectrogram`, :func:`~poe.audio.power_spectrogram`,
:class:`~poe.audio.FeatureExtractor` (clips and background), the
:class:`~poe.audio.StreamingFeatureExtractor` (frame by frame) and the microphone health check
(:mod:`poe.audio.health`) all use it.

Conventions (``scipy.signal.spectrogram`` with ``mode="psd"``; librosa-style names):

- frames of ``n_fft`` samples every ``hop_length`` samples, no padding (``center=False``):
  ``n_frames = 1 + (samples - n_fft) // hop_length``; trailing samples that fill no frame are
  ignored;
- each frame has its mean removed (``detrend=True``, scipy's ``"constant"``), is multiplied by a
  periodic window (default Tukey, shape parameter 0.25: the paper's, and scipy's default) and
  transformed with a real FFT: ``n_fft // 2 + 1`` bins, DC included (85 for ``n_fft=168``);
- the one-sided power ``|X|^2`` is scaled by ``1 / (sr * sum(w^2))`` (``"density"``, 1/Hz for
  audio in full-scale units) or ``1 / sum(w)^2`` (``"spectrum"``) and doubled in every bin except
  DC (and Nyquist for even ``n_fft``);
- only the bins with ``fmin <= f <= fmax`` are kept (the *band*);
- the time average is over linear power: ``mean over frames of |X|^2``, then the per-bin scale
  (:meth:`SpectralFrontEnd.average`, the only place the average is formed).
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.fft

__all__ = ["SpectralFrontEnd", "WINDOWS", "get_window", "fft_frequencies", "band_bins", "frame_count"]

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
    """Centre frequencies of all real-FFT bins, DC included: ``(n_fft // 2 + 1,) float64`` Hz."""
    return np.arange(n_fft // 2 + 1, dtype=np.float64) * (float(sr) / n_fft)


def band_bins(sr: float, n_fft: int, fmin: float = 0.0, fmax: float | None = None) -> slice:
    """Slice of the real-FFT bins with ``fmin <= f <= fmax`` (``fmax=None``: Nyquist).

    ``band_bins(16000, 168)`` is ``slice(0, 85)`` (DC to Nyquist, 85 bins);
    ``band_bins(16000, 168, 50.0)`` is ``slice(1, 85)`` (84 bins, DC dropped).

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


def _check_params(n_fft, hop_length) -> tuple[int, int]:
    if isinstance(n_fft, bool) or not isinstance(n_fft, (int, np.integer)) or n_fft < 2:
        raise ValueError(f"n_fft: expected an int >= 2, got {n_fft!r}")
    if hop_length is None:
        hop_length = n_fft // 2
    if isinstance(hop_length, bool) or not isinstance(hop_length, (int, np.integer)) or hop_length < 1:
        raise ValueError(f"hop_length: expected an int >= 1, got {hop_length!r}")
    return int(n_fft), int(hop_length)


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


class SpectralFrontEnd:
    """Window, band, scaling and frame power shared by batch, streaming and health checks.

    Parameters
    ----------
    sr : float
        Sample rate in Hz.
    n_fft : int
        Frame length in samples (default 168: bins 95.2 Hz apart at 16 kHz).
    hop_length : int, optional
        Frame step in samples (default ``n_fft // 2``).
    window : str, tuple or (n_fft,) array
        Periodic window, default ``("tukey", 0.25)``.
    detrend : bool
        Remove each frame's mean before windowing (default True).
    scaling : {"density", "spectrum"}
        One-sided power spectral density (default) or power spectrum.
    fmin, fmax : float
        Inclusive band of bins kept (default 0 Hz to Nyquist: all ``n_fft // 2 + 1`` bins, DC
        included; the features use ``fmin=50``, which drops DC).

    Attributes
    ----------
    window : (n_fft,) float64
        The window values (read-only).
    band : slice
        Kept real-FFT bins.
    scale : (n_freqs,) float64
        Factor turning the mean ``|rfft|^2`` of each kept bin into density/spectrum (read-only).

    The array methods take **validated** float64 audio ``(..., samples)`` as returned by
    :func:`~poe.audio.as_float_audio` (int16 already scaled, values in [-1, 1], finite).
    """

    def __init__(self, sr: float, *, n_fft: int = 168, hop_length: int | None = None,
                 window=("tukey", 0.25), detrend: bool = True, scaling: str = "density",
                 fmin: float = 0.0, fmax: float | None = None) -> None:
        if isinstance(sr, bool) or not isinstance(sr, (int, float, np.integer, np.floating)):
            raise TypeError(f"sr: expected a sample rate in Hz, got {type(sr).__name__}")
        if not float(sr) > 0:
            raise ValueError(f"sr: expected a sample rate > 0 Hz, got {sr!r}")
        self.n_fft, self.hop_length = _check_params(n_fft, hop_length)
        self.sr = sr
        self.detrend = bool(detrend)
        self.scaling = scaling
        self.fmin, self.fmax = fmin, fmax
        self.window = get_window(window, self.n_fft)
        self.band = band_bins(sr, self.n_fft, fmin, fmax)
        scale = _bin_scale(sr, self.window, scaling, self.n_fft, self.band)
        scale.setflags(write=False)
        self.scale = scale

    @classmethod
    def from_config(cls, config) -> "SpectralFrontEnd":
        """The front end of a :class:`~poe.audio.FeatureConfig` (its sr, n_fft, hop, window, band)."""
        return cls(config.sr, n_fft=config.n_fft, hop_length=config.hop_length, window=config.window_spec,
                   detrend=config.detrend, scaling=config.scaling, fmin=config.fmin, fmax=config.fmax)

    # -- shape bookkeeping -------------------------------------------------------------
    @property
    def n_freqs(self) -> int:
        """Kept bins (85 for ``n_fft=168`` and the full band, 84 from 50 Hz)."""
        return self.band.stop - self.band.start

    @property
    def frequencies(self) -> np.ndarray:
        """Centre frequency of every kept bin, ``(n_freqs,) float64`` Hz."""
        return fft_frequencies(self.sr, self.n_fft)[self.band]

    def n_frames(self, n_samples: int) -> int:
        """Whole frames in ``n_samples`` samples (46 for 4000 samples with the defaults)."""
        return frame_count(n_samples, self.n_fft, self.hop_length)

    def _frames(self, x: np.ndarray) -> np.ndarray:
        if x.shape[-1] < self.n_fft:
            raise ValueError(f"audio: expected at least {self.n_fft} samples (shape (..., samples)), got {x.shape}")
        # the view np.lib.stride_tricks.sliding_window_view(x, n_fft, axis=-1)[..., ::hop, :] gives,
        # made directly (that function's checks cost as much as the FFT of a streaming hop)
        n = frame_count(x.shape[-1], self.n_fft, self.hop_length)
        step = x.strides[-1]
        shape, strides = (*x.shape[:-1], n, self.n_fft), (*x.strides[:-1], step * self.hop_length, step)
        if not x.flags.c_contiguous:
            return np.lib.stride_tricks.as_strided(x, shape, strides, writeable=False)
        frames = np.ndarray(shape, x.dtype, buffer=x, strides=strides)  # a view of x's memory
        frames.flags.writeable = False
        return frames

    # -- the computations --------------------------------------------------------------
    def frame_power(self, x: np.ndarray) -> np.ndarray:
        """Unscaled ``|rfft(window * (frame - mean))|^2`` of every whole frame, kept bins only.

        Parameters
        ----------
        x : (..., samples) float64, validated, ``samples >= n_fft``

        Returns
        -------
        power : (..., n_frames, n_freqs) float64
        """
        spec = self._rfft_frames(x)
        power = spec.real**2
        power += spec.imag**2
        return power[..., self.band]

    def _rfft_frames(self, x: np.ndarray) -> np.ndarray:
        """``rfft(window * (frame - mean))`` of every whole frame, all bins: (..., n_frames, n_fft // 2 + 1)."""
        frames = self._frames(x)
        win = self.window
        weighted = frames * win
        if self.detrend:  # w * (f - mean f), computed as w * f - mean(f) * w
            mean = np.add.reduce(frames, axis=-1, keepdims=True)  # frames.mean's sum and division
            np.true_divide(mean, self.n_fft, out=mean)
            weighted -= mean * win
        return scipy.fft.rfft(weighted, axis=-1)

    def frame_spectrum(self, x: np.ndarray) -> np.ndarray:
        """Unscaled complex ``rfft(window * (frame - mean))`` of every whole frame, kept bins only.

        The cross spectra of :mod:`poe.audio.transfer` are products of these
        (``conj(X) * Y``, scipy's ``csd(x, y)`` convention); ``|frame_spectrum|^2`` is :meth:`frame_power`.

        Parameters
        ----------
        x : (..., samples) float64, validated, ``samples >= n_fft``

        Returns
        -------
        spectrum : (..., n_frames, n_freqs) complex128
        """
        return self._rfft_frames(x)[..., self.band]

    def average(self, frame_power: np.ndarray) -> np.ndarray:
        """Time average of unscaled frame powers, scaled: ``(..., n_frames, n_freqs) -> (..., n_freqs)``.

        This is the one place where the time-averaged power is formed (mean over frames of the
        linear power, then :attr:`scale`); batch, streaming and health checks all end here.
        """
        return frame_power.mean(axis=-2) * self.scale

    def mean_power(self, x: np.ndarray) -> np.ndarray:
        """Time-averaged power spectrum, ``(..., samples) -> (..., n_freqs)`` float64.

        Rows are processed in chunks so that the framed copy stays small (in cache).
        """
        lead = x.shape[:-1]
        flat = x.reshape(-1, x.shape[-1])
        rows = flat.shape[0]
        per_row = max(1, self.n_frames(x.shape[-1]) * self.n_fft)
        step = max(1, _MAX_FRAME_ELEMENTS // per_row)
        if rows <= step:
            return self.average(self.frame_power(flat)).reshape(*lead, -1)
        out = np.empty((rows, self.n_freqs))
        for start in range(0, rows, step):
            out[start : start + step] = self.average(self.frame_power(flat[start : start + step]))
        return out.reshape(*lead, -1)

    def spectrogram(self, x: np.ndarray) -> np.ndarray:
        """Scaled power of every frame, ``(..., samples) -> (..., n_freqs, n_frames)`` float64."""
        return np.swapaxes(self.frame_power(x) * self.scale, -1, -2)

    def __repr__(self) -> str:
        return (f"SpectralFrontEnd(sr={self.sr}, n_fft={self.n_fft}, hop_length={self.hop_length}, "
                f"detrend={self.detrend}, scaling={self.scaling!r}, band=bins {self.band.start}..{self.band.stop - 1}, "
                f"n_freqs={self.n_freqs})")
