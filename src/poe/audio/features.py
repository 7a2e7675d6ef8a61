"""The paper's acoustic feature: background-subtracted, time-averaged spectra of six mics.

At start-up a 1.0 s background recording is turned into one time-averaged spectrum
per microphone.  Every 0.25 s clip is turned into the same kind of spectrum, the
background of its microphone is subtracted, and the microphones are concatenated
(mic-major: all bins of the first used microphone, then the next, ...).

Defaults (see ``docs/audio.md``): 16 kHz, ``n_fft=168`` (bins 95.2 Hz apart),
hop 84, Tukey(0.25) window, mean removed per frame, one-sided power spectral
density, band 50 Hz to Nyquist (every bin except DC: 84 per microphone), features
in dB (``10 log10(P_clip) - 10 log10(P_background)``), all six microphones:
**504 values** (the paper reports 512).

Microphones are numbered ``mic1`` .. ``mic6`` as in the paper; index 0 is ``mic1``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Literal

import numpy as np

from .spectrogram import (
    WINDOWS,
    _bin_scale,
    band_bins,
    fft_frequencies,
    frame_count,
    get_window,
    mean_frame_power,
    power_to_db,
)
from .validation import as_float_audio, check_sample_rate

logger = logging.getLogger(__name__)

__all__ = ["FeatureConfig", "FeatureExtractor", "MIC_NAMES", "mic_name", "mic_index"]

#: Names of the six microphones in the paper; ``MIC_NAMES[i]`` is channel ``i``.
MIC_NAMES = ("mic1", "mic2", "mic3", "mic4", "mic5", "mic6")


def mic_name(index: int) -> str:
    """Paper name of the microphone on channel ``index`` (0-based): ``0 -> "mic1"``."""
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or index < 0:
        raise ValueError(f"mic index: expected an int >= 0, got {index!r}")
    return f"mic{int(index) + 1}"


def mic_index(name: str) -> int:
    """0-based channel of a paper microphone name: ``"mic1" -> 0``."""
    if not isinstance(name, str) or not name.startswith("mic") or not name[3:].isdigit() or int(name[3:]) < 1:
        raise ValueError(f"mic name: expected 'mic1', 'mic2', ..., got {name!r}")
    return int(name[3:]) - 1


@dataclass
class FeatureConfig:
    """How audio clips become feature vectors.

    Attributes
    ----------
    sr : int
        Sample rate in Hz of background and clips (16000).
    n_fft : int
        Frame length in samples (168: 10.5 ms, bins ``sr / n_fft`` = 95.2 Hz apart; 168 = 2^3 * 3 * 7
        keeps the FFT fast).
    hop_length : int
        Frame step in samples (84: 50 % overlap; 46 frames per 0.25 s clip).
    window : {"tukey", "hann", "hamming", "blackman", "boxcar"}
        Periodic window ("tukey", as in the paper).
    tukey_alpha : float
        Tukey shape parameter in [0, 1] (0.25, as in the paper); ignored by other windows.
    detrend : bool
        Remove each frame's mean before windowing (True, scipy's default).
    scaling : {"density", "spectrum"}
        One-sided power spectral density (default) or power spectrum.
    fmin, fmax : float
        Inclusive band of bins kept, Hz (50 Hz to ``None`` = Nyquist: all bins but DC).
    db : bool
        True: feature = ``10 log10(P_clip) - 10 log10(P_background)`` (dB re background);
        False: feature = ``P_clip - P_background`` (linear power).
    amin : float
        Power floor before the logarithm (1e-20; int16 noise is around 1e-13 /Hz).
    n_channels : int
        Channels in every recording (6).
    mics : tuple of int, optional
        0-based channels used, in output order (``None``: all; ``(1, 2, 3, 4, 5)`` is the
        paper's "-mic1" ablation).
    clip_seconds : float
        Length of one clip (0.25 s): the window of the streaming extractor.
    background_seconds : float
        Length of the background recording (1.0 s), for recorders.
    """

    sr: int = 16000
    n_fft: int = 168
    hop_length: int = 84
    window: Literal["tukey", "hann", "hamming", "blackman", "boxcar"] = "tukey"
    tukey_alpha: float = 0.25
    detrend: bool = True
    scaling: Literal["density", "spectrum"] = "density"
    fmin: float = 50.0
    fmax: float | None = None
    db: bool = True
    amin: float = 1e-20
    n_channels: int = 6
    mics: tuple[int, ...] | None = None
    clip_seconds: float = 0.25
    background_seconds: float = 1.0

    def __post_init__(self) -> None:
        def _int(name: str, lo: int) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"{name}: expected an int >= {lo}, got {v!r}")

        _int("sr", 1)
        _int("n_fft", 2)
        _int("hop_length", 1)
        _int("n_channels", 1)
        if self.window not in WINDOWS:
            raise ValueError(f"window: expected one of {list(WINDOWS)}, got {self.window!r}")
        if not 0.0 <= float(self.tukey_alpha) <= 1.0:
            raise ValueError(f"tukey_alpha: expected a float in [0, 1], got {self.tukey_alpha!r}")
        if self.scaling not in ("density", "spectrum"):
            raise ValueError(f"scaling: expected 'density' or 'spectrum', got {self.scaling!r}")
        if not isinstance(self.detrend, bool) or not isinstance(self.db, bool):
            raise ValueError(f"detrend, db: expected bools, got {self.detrend!r}, {self.db!r}")
        if not float(self.amin) > 0:
            raise ValueError(f"amin: expected a positive float, got {self.amin!r}")
        nyquist = self.sr / 2
        if not 0.0 <= float(self.fmin) <= nyquist:
            raise ValueError(f"fmin: expected a frequency in [0, {nyquist}] Hz, got {self.fmin!r}")
        if self.fmax is not None and not float(self.fmin) <= float(self.fmax):
            raise ValueError(f"fmax: expected None or >= fmin={self.fmin} Hz, got {self.fmax!r}")
        if self.mics is not None:
            mics = tuple(self.mics)
            bad = [m for m in mics if isinstance(m, bool) or not isinstance(m, (int, np.integer))
                   or not 0 <= m < self.n_channels]
            if not mics or bad or len(set(mics)) != len(mics):
                raise ValueError(
                    f"mics: expected distinct channel indices in [0, {self.n_channels - 1}] "
                    f"(0 = mic1), got {self.mics!r}"
                )
            self.mics = tuple(int(m) for m in mics)
        for name in ("clip_seconds", "background_seconds"):
            if not float(getattr(self, name)) * self.sr >= self.n_fft:
                raise ValueError(
                    f"{name}: expected at least n_fft / sr = {self.n_fft / self.sr:.4g} s, "
                    f"got {getattr(self, name)!r}"
                )
        band_bins(self.sr, self.n_fft, self.fmin, self.fmax)  # raises if the band is empty

    # -- derived quantities ------------------------------------------------------------
    @property
    def mic_indices(self) -> tuple[int, ...]:
        """0-based channels used, in output order."""
        return tuple(range(self.n_channels)) if self.mics is None else tuple(self.mics)

    @property
    def window_spec(self):
        """The window as :func:`scipy.signal.get_window` takes it, e.g. ``("tukey", 0.25)``."""
        return ("tukey", float(self.tukey_alpha)) if self.window == "tukey" else self.window

    @property
    def band(self) -> slice:
        """Slice of the real-FFT bins kept."""
        return band_bins(self.sr, self.n_fft, self.fmin, self.fmax)

    @property
    def frequencies(self) -> np.ndarray:
        """Centre frequency of every kept bin, ``(n_freqs,) float64`` Hz."""
        return fft_frequencies(self.sr, self.n_fft)[self.band]

    @property
    def n_freqs(self) -> int:
        """Kept bins per microphone."""
        b = self.band
        return b.stop - b.start

    @property
    def dim(self) -> int:
        """Length of one feature vector: ``len(mics) * n_freqs``."""
        return len(self.mic_indices) * self.n_freqs

    @property
    def clip_samples(self) -> int:
        return int(round(self.clip_seconds * self.sr))


class FeatureExtractor:
    """Turns clips into background-subtracted feature vectors.

    Parameters
    ----------
    config : FeatureConfig
    background : (n_channels, samples) int16 or float array
        The background recording (all channels; at least ``n_fft`` samples).
    sr : int, optional
        Sample rate of ``background`` in Hz; must equal ``config.sr`` if given.

    Examples
    --------
    >>> fx = FeatureExtractor(FeatureConfig(), background)   # background (6, 16000)
    >>> fx.transform(clip).shape                               # clip (6, 4000)
    (504,)
    """

    def __init__(self, config: FeatureConfig, background, sr: int | None = None) -> None:
        if not isinstance(config, FeatureConfig):
            raise ValueError(f"config: expected a FeatureConfig, got {type(config).__name__}")
        check_sample_rate(sr, config.sr, "background sr")
        self.config = config
        self._setup()
        bg = self._prepare(background, "background", ndim=2)
        self._set_background_power(self._mean_power(bg))

    @classmethod
    def from_background_power(cls, config: FeatureConfig, power) -> "FeatureExtractor":
        """Build from a stored background spectrum (:attr:`background_power`).

        Parameters
        ----------
        power : (len(mics), n_freqs) float
            Time-averaged background power of the used microphones.
        """
        self = cls.__new__(cls)
        if not isinstance(config, FeatureConfig):
            raise ValueError(f"config: expected a FeatureConfig, got {type(config).__name__}")
        self.config = config
        self._setup()
        p = np.asarray(power, dtype=np.float64)
        shape = (len(config.mic_indices), config.n_freqs)
        if p.shape != shape:
            raise ValueError(f"background power: expected shape {shape}, got {p.shape}")
        if not np.all(np.isfinite(p)) or np.any(p < 0):
            raise ValueError("background power: expected finite values >= 0")
        self._set_background_power(p.copy())
        return self

    # -- internals ---------------------------------------------------------------------
    def _setup(self) -> None:
        c = self.config
        self._mics = np.asarray(c.mic_indices)
        self._all_mics = self._mics.size == c.n_channels and np.array_equal(
            self._mics, np.arange(c.n_channels)
        )
        self._band = c.band
        self._win = get_window(c.window_spec, c.n_fft)
        self._scale = _bin_scale(c.sr, self._win, c.scaling, c.n_fft, self._band)

    def _set_background_power(self, power: np.ndarray) -> None:
        power.setflags(write=False)
        self._bg_power = power
        self._bg_ref = power_to_db(power, self.config.amin) if self.config.db else power
        if np.any(power <= self.config.amin):
            logger.warning("background spectrum is at the floor amin in some bins (silent channel?)")

    def _prepare(self, audio, name: str, ndim: int) -> np.ndarray:
        """Validate, scale and select the used microphones: (..., len(mics), samples)."""
        c = self.config
        x = as_float_audio(audio, name, ndim=ndim, n_channels=c.n_channels, min_samples=c.n_fft)
        return x if self._all_mics else x[..., self._mics, :]

    def _mean_power(self, x: np.ndarray) -> np.ndarray:
        """Scaled time-averaged power, (..., mics, samples) -> (..., mics, n_freqs)."""
        c = self.config
        lead = x.shape[:-1]
        p = mean_frame_power(x.reshape(-1, x.shape[-1]), c.n_fft, c.hop_length, self._win,
                             c.detrend, self._band)
        p *= self._scale
        return p.reshape(*lead, -1)

    def features_from_power(self, power) -> np.ndarray:
        """Feature vector(s) from time-averaged clip power of the used mics.

        Parameters
        ----------
        power : (..., len(mics), n_freqs) float

        Returns
        -------
        features : (..., dim) float64
        """
        p = np.asarray(power, dtype=np.float64)
        if p.shape[-2:] != self._bg_power.shape:
            raise ValueError(
                f"power: expected shape (..., {self._bg_power.shape[0]}, {self._bg_power.shape[1]}), got {p.shape}"
            )
        val = power_to_db(p, self.config.amin) if self.config.db else p
        out = val - self._bg_ref
        return out.reshape(*p.shape[:-2], -1)

    # -- public API --------------------------------------------------------------------
    @property
    def dim(self) -> int:
        """Length of one feature vector."""
        return self.config.dim

    @property
    def frequencies(self) -> np.ndarray:
        """Centre frequency of each bin of one microphone's block, ``(n_freqs,)`` Hz."""
        return self.config.frequencies

    @property
    def background_power(self) -> np.ndarray:
        """Time-averaged background power of the used mics, ``(len(mics), n_freqs)`` (read-only)."""
        return self._bg_power

    def feature_names(self) -> list[str]:
        """``"mic<k>@<f>Hz"`` for every entry of the feature vector, in order."""
        freqs = self.frequencies
        return [f"{mic_name(m)}@{f:.1f}Hz" for m in self.config.mic_indices for f in freqs]

    def n_frames(self, n_samples: int) -> int:
        """Frames averaged for a clip of ``n_samples`` samples."""
        return frame_count(n_samples, self.config.n_fft, self.config.hop_length)

    def transform(self, clip, *, sr: int | None = None) -> np.ndarray:
        """Feature vector of one clip.

        Parameters
        ----------
        clip : (n_channels, samples) int16 or float array
            All channels of the recording (``samples >= n_fft``).
        sr : int, optional
            Sample rate of the clip; must equal ``config.sr`` if given.

        Returns
        -------
        features : (dim,) float64
        """
        check_sample_rate(sr, self.config.sr, "clip sr")
        x = self._prepare(clip, "clip", ndim=2)
        return self.features_from_power(self._mean_power(x))

    def transform_batch(self, clips, *, sr: int | None = None) -> np.ndarray:
        """Feature vectors of a batch of clips of equal length.

        Parameters
        ----------
        clips : (batch, n_channels, samples) int16 or float array

        Returns
        -------
        features : (batch, dim) float64
        """
        check_sample_rate(sr, self.config.sr, "clips sr")
        x = self._prepare(clips, "clips", ndim=3)
        return self.features_from_power(self._mean_power(x))

    __call__ = transform

    def __repr__(self) -> str:
        return f"FeatureExtractor(dim={self.dim}, mics={list(self.config.mic_indices)}, config={self.config!r})"
