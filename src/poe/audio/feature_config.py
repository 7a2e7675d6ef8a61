"""How clips become feature vectors: :class:`FeatureConfig` (the ``features:`` section of a run).

``kind`` selects the feature (``docs/features.md``): ``"power"`` (the paper's, the default),
``"transfer"``, ``"transfer+coherence"``, ``"relative"`` (these three need the speaker drive, the
``reference`` channels) or ``"power_relative"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from ..validation import check_choice, check_float, check_int
from .audio_format import AudioFormat
from .frontend import WINDOWS, SpectralFrontEnd, band_bins, fft_frequencies
from .transfer import KINDS, kind_dim, needs_reference

__all__ = ["FeatureConfig"]

@dataclass
class FeatureConfig:
    """How audio clips become feature vectors.

    Attributes
    ----------
    kind : {"power", "transfer", "transfer+coherence", "relative", "power_relative"}
        Which feature (``docs/features.md``): ``"power"`` (the paper's, default): dB power re background;
        ``"transfer"``: ``|H1|`` in dB re the background's ``|H1|`` (``H1 = S_xy / S_xx`` from the speaker
        drive x, the mean of the ``reference`` channels); ``"transfer+coherence"``: plus the coherence
        ``gamma^2`` per microphone and bin; ``"relative"``: transfer relative to the mean over the used
        microphones, plus cos / sin of the interchannel phase (PHAT) of each microphone against the first
        used one (the vector is microphone-major for every kind); ``"power_relative"``: power relative
        to the mean over the used microphones (no drive).
    sr : int
        Sample rate in Hz of background and clips (16000).
    n_fft : int
        Frame length in samples (168: 10.5 ms, bins ``sr / n_fft`` = 95.2 Hz apart; 168 = 2^3 * 3 * 7
        keeps the FFT fast). The frame-length option of every kind: longer frames (e.g. 512 with hop 256)
        raise the coherence when the response is long, at fewer frames per clip and more bins.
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
        False: feature = ``P_clip - P_background`` (linear power; ``kind="power"`` only).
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
    other_drives : int
        Other speakers whose drives follow the own one in the ``reference`` channels (0: only the
        own speaker's; ``kind="transfer"`` only). The reference channels are then ``1 +
        other_drives`` equal groups, the own speaker's first, and the transfer is the own drive's
        entry of the multiple-input estimate ``H = S_xx^{-1} S_xy`` (:mod:`poe.audio.transfer`): a
        gripper's microphones hear every speaker, and the others' sound is explained by their drives
        instead of being averaged out (docs/gripper.md, "Separation").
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
    kind: Literal["power", "transfer", "transfer+coherence", "relative", "power_relative"] = "power"
    other_drives: int = 0

    def __post_init__(self) -> None:
        check_choice("kind", self.kind, KINDS)
        check_int("other_drives", self.other_drives, minimum=0)
        if self.other_drives and self.kind != "transfer":
            raise ValueError(f"other_drives: the multiple-input transfer is defined for kind='transfer'; "
                             f"got other_drives={self.other_drives} with kind={self.kind!r}")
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
        if self.kind != "power" and not self.db:
            raise ValueError(f"db: kind={self.kind!r} is defined in dB (db=True); db=False is for kind='power' only")
        if self.kind in ("relative", "power_relative") and len(self.mic_indices) < 2:
            raise ValueError(f"mics: kind={self.kind!r} is relative to the mean over microphones and needs "
                             f"at least 2, got {self.mics!r}")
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
    def needs_reference(self) -> bool:
        """Whether this kind needs the speaker drive (the ``reference`` channels) next to every clip."""
        return needs_reference(self.kind)

    @property
    def drives(self) -> int:
        """Drives in the reference channels: ``1 + other_drives`` (the own speaker's first)."""
        return 1 + int(self.other_drives)

    @property
    def dim(self) -> int:
        """Length of one feature vector: ``len(mics) * n_freqs`` (power, power_relative, transfer); twice
        that for transfer+coherence, three times for relative (microphone-major blocks)."""
        return kind_dim(self.kind, len(self.mic_indices), self.n_freqs)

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
