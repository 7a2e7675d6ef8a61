"""The paper's acoustic feature: background-subtracted, time-averaged spectra of six mics.

At start-up a 1.0 s background recording is turned into one time-averaged spectrum
per microphone.  Every 0.25 s clip is turned into the same kind of spectrum, the
background of its microphone is subtracted, and the microphones are concatenated
(mic-major: all bins of the first used microphone, then the next, ...).

Defaults (see ``docs/audio.md``): 16 kHz, ``n_fft=168`` (bins 95.2 Hz apart),
hop 84, Tukey(0.25) window, mean removed per frame, one-sided power spectral
density, band 50 Hz to Nyquist (every real-FFT bin except DC: 85 - 1 = 84 per microphone; DC is
only window leakage after the per-frame mean removal), features
in dB (``10 log10(P_clip) - 10 log10(P_background)``), all six microphones:
**504 values** (the paper reports 512).

Microphones are numbered ``mic1`` .. ``mic6`` as in the paper; index 0 is ``mic1``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from ..validation import check_choice, check_float, check_int
from .audio_format import AudioFormat
from .frontend import WINDOWS, SpectralFrontEnd, band_bins, fft_frequencies
from .mics import MIC_NAMES, mic_index, mic_name
from .spectrogram import power_to_db
from .validation import as_float_audio, check_sample_rate

logger = logging.getLogger(__name__)

__all__ = ["FeatureConfig", "FeatureExtractor", "MIC_NAMES", "mic_name", "mic_index"]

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
    clip_s : float
        Length of one clip (0.25 s): the window of the streaming extractor.
    background_s : float
        Length of the background recording (1.0 s), for recorders.
    """

    #: Old YAML keys still accepted (saved runs of poe <= 0.1), see :mod:`poe.config`.
    RENAMED_KEYS: ClassVar[dict[str, str]] = {"clip_seconds": "clip_s", "background_seconds": "background_s"}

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
    clip_s: float = 0.25
    background_s: float = 1.0

    def __post_init__(self) -> None:
        check_int("sr", self.sr)
        check_int("n_fft", self.n_fft, minimum=2)
        check_int("hop_length", self.hop_length)
        check_int("n_channels", self.n_channels)
        check_choice("window", self.window, WINDOWS)
        check_float("tukey_alpha", self.tukey_alpha, minimum=0.0, strict=False, maximum=1.0)
        check_choice("scaling", self.scaling, ("density", "spectrum"))
        if not isinstance(self.detrend, bool) or not isinstance(self.db, bool):
            raise TypeError(f"detrend, db: expected bools, got {self.detrend!r}, {self.db!r}")
        check_float("amin", self.amin)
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
        for name in ("clip_s", "background_s"):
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
        """Slice of the real-FFT bins kept (``slice(1, 85)`` by default: DC dropped)."""
        return band_bins(self.sr, self.n_fft, self.fmin, self.fmax)

    @property
    def frequencies(self) -> np.ndarray:
        """Centre frequency of every kept bin, ``(n_freqs,) float64`` Hz."""
        return fft_frequencies(self.sr, self.n_fft)[self.band]

    @property
    def n_freqs(self) -> int:
        """Kept bins per microphone (84 by default: the 85 real-FFT bins of ``n_fft=168`` minus DC)."""
        b = self.band
        return b.stop - b.start

    @property
    def dim(self) -> int:
        """Length of one feature vector: ``len(mics) * n_freqs``."""
        return len(self.mic_indices) * self.n_freqs

    @property
    def clip_samples(self) -> int:
        """Samples per clip, ``round(clip_s * sr)`` (4000)."""
        return int(round(self.clip_s * self.sr))

    # -- the shared recording format ---------------------------------------------------
    @property
    def audio_format(self) -> AudioFormat:
        """This config's recording format: ``AudioFormat(sr, n_channels, clip_s, background_s)``."""
        return AudioFormat(sr=int(self.sr), n_channels=int(self.n_channels),
                           clip_s=self.clip_s, background_s=self.background_s)

    @classmethod
    def from_audio_format(cls, audio_format: AudioFormat, **kwargs) -> "FeatureConfig":
        """A config whose ``sr``, ``n_channels``, clip and background lengths are ``audio_format``'s.

        ``kwargs`` set the other fields (``FeatureConfig.from_audio_format(fmt, mics=(1, 2, 3, 4, 5))``).
        """
        if not isinstance(audio_format, AudioFormat):
            raise TypeError(f"audio_format: expected an AudioFormat, got {type(audio_format).__name__}")
        taken = sorted(set(kwargs) & {"sr", "n_channels", "clip_s", "background_s"})
        if taken:
            raise ValueError(f"from_audio_format: {taken} come from the AudioFormat; pass the other fields only")
        return cls(sr=audio_format.sr, n_channels=audio_format.n_channels, clip_s=audio_format.clip_s,
                   background_s=audio_format.background_s, **kwargs)

    def check_audio_format(self, audio_format: AudioFormat, *, lengths: bool = False) -> None:
        """Raise ``ValueError`` naming every field where ``audio_format`` differs from this config.

        ``sr`` and ``n_channels`` are always compared; the clip and background lengths only with
        ``lengths=True`` (the features work on clips of any length >= ``n_fft``).
        """
        if not isinstance(audio_format, AudioFormat):
            raise TypeError(f"audio_format: expected an AudioFormat, got {type(audio_format).__name__}")
        pairs = [("sr", self.sr, audio_format.sr), ("n_channels", self.n_channels, audio_format.n_channels)]
        if lengths:
            pairs += [("clip_s", self.clip_s, audio_format.clip_s),
                      ("background_s", self.background_s, audio_format.background_s)]
        diff = [f"{name}={mine!r} (audio format: {theirs!r})" for name, mine, theirs in pairs
                if float(mine) != float(theirs)]
        if diff:
            raise ValueError(f"features: config does not match the recording's audio format: {', '.join(diff)}")

    def front_end(self) -> SpectralFrontEnd:
        """A :class:`SpectralFrontEnd` with this config's sr, frames, window, scaling and band."""
        return SpectralFrontEnd.from_config(self)


def _check_config(config) -> None:
    if not isinstance(config, FeatureConfig):
        raise TypeError(f"config: expected a FeatureConfig, got {type(config).__name__}")


class FeatureExtractor:
    """Turns clips into background-subtracted feature vectors.

    Parameters
    ----------
    config : FeatureConfig
    background : (n_channels, samples) int16 or float array
        The background recording (all channels; at least ``n_fft`` samples).
    sr : int, optional
        Sample rate of ``background`` in Hz; must equal ``config.sr`` if given.
    audio_format : AudioFormat, optional
        The recording's format; its ``sr`` and ``n_channels`` must equal the config's
        (:meth:`FeatureConfig.check_audio_format`).

    Attributes
    ----------
    config : FeatureConfig
    front_end : SpectralFrontEnd
        Window, band, scaling and frame power (shared with :class:`StreamingFeatureExtractor`).

    Examples
    --------
    >>> fx = FeatureExtractor(FeatureConfig(), background)   # background (6, 16000)
    >>> fx.transform(clip).shape                               # clip (6, 4000)
    (504,)
    """

    def __init__(self, config: FeatureConfig, background, sr: int | None = None, *,
                 audio_format: AudioFormat | None = None) -> None:
        _check_config(config)
        check_sample_rate(sr, config.sr, "background sr")
        if audio_format is not None:
            config.check_audio_format(audio_format)
        self._setup(config)
        bg = self.prepare(background, "background")
        self._set_background_power(self.front_end.mean_power(bg))

    @classmethod
    def from_background_power(cls, config: FeatureConfig, power) -> "FeatureExtractor":
        """Build from a stored background spectrum (:attr:`background_power`).

        Parameters
        ----------
        power : (len(mics), n_freqs) float
            Time-averaged background power of the used microphones.
        """
        _check_config(config)
        self = cls.__new__(cls)
        self._setup(config)
        p = np.asarray(power, dtype=np.float64)
        shape = (len(config.mic_indices), config.n_freqs)
        if p.shape != shape:
            raise ValueError(f"background power: expected shape {shape}, got {p.shape}")
        if not np.all(np.isfinite(p)) or np.any(p < 0):
            raise ValueError("background power: expected finite values >= 0")
        self._set_background_power(p.copy())
        return self

    # -- internals ---------------------------------------------------------------------
    def _setup(self, config: FeatureConfig) -> None:
        self.config = config
        self.front_end = config.front_end()
        self._mic_rows = np.asarray(config.mic_indices)
        self._all_mics = self._mic_rows.size == config.n_channels and np.array_equal(
            self._mic_rows, np.arange(config.n_channels)
        )

    def _set_background_power(self, power: np.ndarray) -> None:
        power.setflags(write=False)
        self._bg_power = power
        self._bg_ref = power_to_db(power, self.config.amin) if self.config.db else power
        if np.any(power <= self.config.amin):
            logger.warning("background spectrum is at the floor amin in some bins (silent channel?)")

    # -- public API --------------------------------------------------------------------
    def prepare(self, audio, name: str = "clip", *, batch: bool = False,
                min_samples: int | None = None) -> np.ndarray:
        """Validate audio (:func:`as_float_audio`), scale it and keep the used microphones.

        Parameters
        ----------
        audio : (n_channels, samples) or, with ``batch=True``, (batch, n_channels, samples)
            int16 or float in [-1, 1].
        name : str
            What the array is called in errors (``"clip"``, ``"clips"``, ``"block"``).
        min_samples : int, optional
            Fewest samples accepted (default ``n_fft``; the streaming extractor passes 0).

        Returns
        -------
        audio : (..., len(mics), samples) float64
        """
        c = self.config
        x = as_float_audio(audio, name, ndim=3 if batch else 2, n_channels=c.n_channels,
                           min_samples=c.n_fft if min_samples is None else min_samples)
        return x if self._all_mics else x[..., self._mic_rows, :]

    def features_from_power(self, power) -> np.ndarray:
        """Feature vector(s) from time-averaged clip power of the used mics.

        Parameters
        ----------
        power : (..., len(mics), n_freqs) float
            As :meth:`SpectralFrontEnd.mean_power` gives it.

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

    @property
    def mics(self) -> tuple[int, ...]:
        """0-based channels used, in output order (``config.mic_indices``)."""
        return self.config.mic_indices

    @property
    def dim(self) -> int:
        """Length of one feature vector."""
        return self.config.dim

    @property
    def frequencies(self) -> np.ndarray:
        """Centre frequency of each bin of one microphone's block, ``(n_freqs,)`` Hz."""
        return self.front_end.frequencies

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
        return self.front_end.n_frames(n_samples)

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
        return self.features_from_power(self.front_end.mean_power(self.prepare(clip, "clip")))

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
        x = self.prepare(clips, "clips", batch=True)
        return self.features_from_power(self.front_end.mean_power(x))

    __call__ = transform

    def __repr__(self) -> str:
        return f"FeatureExtractor(dim={self.dim}, mics={list(self.config.mic_indices)}, config={self.config!r})"
