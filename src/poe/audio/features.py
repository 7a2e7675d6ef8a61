"""Feature vectors from clips: :class:`FeatureExtractor` (batch) for every feature kind.

The paper's feature (``kind="power"``, the default): at start-up a 1.0 s background recording is
turned into one time-averaged spectrum per microphone.  Every 0.25 s clip is turned into the same
kind of spectrum, the background of its microphone is subtracted, and the microphones are
concatenated (mic-major: all bins of the first used microphone, then the next, ...).

Defaults (see ``docs/audio.md``): 16 kHz, ``n_fft=168`` (bins 95.2 Hz apart),
hop 84, Tukey(0.25) window, mean removed per frame, one-sided power spectral
density, band 50 Hz to Nyquist (every real-FFT bin except DC: 85 - 1 = 84 per microphone; DC is
only window leakage after the per-frame mean removal), features
in dB (``10 log10(P_clip) - 10 log10(P_background)``), all six microphones:
**504 values** (the paper reports 512).

The other kinds (``transfer``, ``transfer+coherence``, ``relative``, ``power_relative``) use the same
front end and background convention; the first three also take the speaker drive, the ``reference``
channels ``(r, samples)`` recorded next to every clip and the background (:mod:`poe.audio.transfer`,
``docs/features.md``).

Microphones are numbered ``mic1`` .. ``mic6`` as in the paper; index 0 is ``mic1``.
"""

from __future__ import annotations

import logging

import numpy as np

from . import transfer as kinds
from .audio_format import AudioFormat
from .feature_config import FeatureConfig
from .mics import MIC_NAMES, mic_index, mic_name
from .spectrogram import power_to_db
from .validation import as_float_audio, check_sample_rate

logger = logging.getLogger(__name__)

# Clips whose complex frame moments are formed at once by transform_batch (about 1 MB each by default).
_CLIPS_PER_CHUNK = 8

__all__ = ["FeatureConfig", "FeatureExtractor", "MIC_NAMES", "mic_name", "mic_index"]


def _check_config(config) -> None:
    if not isinstance(config, FeatureConfig):
        raise TypeError(f"config: expected a FeatureConfig, got {type(config).__name__}")


class FeatureExtractor:
    """Turns clips into background-subtracted feature vectors (any ``config.kind``).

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
    background_reference : (r, samples) int16 or float array, optional
        The speaker drive recorded with the background (the loopback channels); required for the
        kinds that need a reference (:attr:`FeatureConfig.needs_reference`), refused otherwise.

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
    >>> fx = FeatureExtractor(FeatureConfig(kind="transfer"), background, background_reference=bg_ref)
    >>> fx.transform(clip, reference=ref).shape                # ref (2, 4000): the loopback channels
    (504,)
    """

    def __init__(self, config: FeatureConfig, background, sr: int | None = None, *,
                 audio_format: AudioFormat | None = None, background_reference=None) -> None:
        _check_config(config)
        check_sample_rate(sr, config.sr, "background sr")
        if audio_format is not None:
            config.check_audio_format(audio_format)
        self._setup(config)
        bg = self.prepare(background, "background")
        drive = self.prepare_reference(background_reference, bg.shape[-1], "background_reference")
        avg = self.moments(bg, drive)
        n = len(config.mic_indices)
        g = config.drives
        transfer = kinds.level_from_moments(config.kind, avg, n, g) if config.needs_reference else None
        self._set_background(kinds.power_from_moments(config.kind, avg, n, g), transfer)

    @classmethod
    def from_background_power(cls, config: FeatureConfig, power, transfer=None) -> "FeatureExtractor":
        """Build from a stored background spectrum (:attr:`background_power`, :attr:`background_transfer`).

        Parameters
        ----------
        power : (len(mics), n_freqs) float
            Time-averaged background power of the used microphones.
        transfer : (len(mics), n_freqs) float, optional
            The background's ``|H1|^2``; required for the kinds that need a reference, else not allowed.
        """
        _check_config(config)
        self = cls.__new__(cls)
        self._setup(config)
        shape = (len(config.mic_indices), config.n_freqs)
        arrays = []
        for name, value in (("background power", power), ("background transfer", transfer)):
            if value is None:
                arrays.append(None)
                continue
            p = np.array(value, dtype=np.float64)
            if p.shape != shape:
                raise ValueError(f"{name}: expected shape {shape}, got {p.shape}")
            if not np.all(np.isfinite(p)) or np.any(p < 0):
                raise ValueError(f"{name}: expected finite values >= 0")
            arrays.append(p)
        if (arrays[1] is None) == config.needs_reference:
            need = "requires" if config.needs_reference else "takes no"
            raise ValueError(f"background transfer: kind={config.kind!r} {need} the background's |H1|^2 "
                             f"(transfer=, shape {shape})")
        self._set_background(*arrays)
        return self

    # -- internals ---------------------------------------------------------------------
    def _setup(self, config: FeatureConfig) -> None:
        self.config = config
        self.front_end = config.front_end()
        self._mic_rows = np.asarray(config.mic_indices)
        self._all_mics = self._mic_rows.size == config.n_channels and np.array_equal(
            self._mic_rows, np.arange(config.n_channels)
        )

    def _set_background(self, power: np.ndarray, transfer: np.ndarray | None) -> None:
        power.setflags(write=False)
        self._bg_power = power
        self._bg_transfer = transfer
        level = power
        if transfer is not None:
            transfer.setflags(write=False)
            level = transfer
        self._bg_ref = power_to_db(level, self.config.amin) if self.config.db else level
        if np.any(level <= self.config.amin):
            logger.warning("background spectrum is at the floor amin in some bins (silent channel?)")

    # -- public API --------------------------------------------------------------------
    @property
    def needs_reference(self) -> bool:
        """Whether :meth:`transform` needs ``reference=`` (the speaker drive) for this kind."""
        return self.config.needs_reference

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

    def prepare_reference(self, reference, n_samples: int, name: str = "reference", *,
                          batch: bool = False, batch_size: int | None = None) -> np.ndarray | None:
        """Validate the speaker drive next to a clip and average its channels.

        Parameters
        ----------
        reference : (r, samples) or, with ``batch=True``, (batch, r, samples) int16 or float, or None
            The loopback channel(s), as many samples as the clip (``n_samples``); with
            ``config.other_drives`` > 0, ``1 + other_drives`` equal groups of channels, the own
            speaker's first.

        Returns
        -------
        drive : (..., samples) float64, (..., 1 + other_drives, samples) with other drives, or None
            for the kinds that need no reference

        Raises
        ------
        ValueError
            Missing for a kind that needs it, given for one that does not, or the wrong shape.
        """
        kind = self.config.kind
        if not self.config.needs_reference:
            if reference is not None:
                raise ValueError(f"{name}: kind={kind!r} takes no reference (only "
                                 f"{sorted(kinds.REFERENCE_KINDS)} use the speaker drive)")
            return None
        layout = "(batch, r, samples)" if batch else "(r, samples)"
        if reference is None:
            raise ValueError(f"{name}: kind={kind!r} needs the speaker drive next to the clip, shape "
                             f"{layout}; got None")
        ref = as_float_audio(reference, name, ndim=3 if batch else 2, min_samples=0, layout=layout)
        if ref.shape[-1] != n_samples or ref.shape[-2] < 1 or (batch and ref.shape[0] != batch_size):
            want = f"({batch_size}, r, {n_samples})" if batch else f"(r, {n_samples})"
            raise ValueError(f"{name}: expected shape {want} like the audio, got {ref.shape}")
        g = self.config.drives
        if ref.shape[-2] == g:  # one channel per drive: its mean is 0.0 + x (what .mean computes, bit for bit)
            out = np.add(ref, 0.0)
            return out[..., 0, :] if g == 1 else out
        if g == 1:
            return ref.mean(axis=-2)
        if ref.shape[-2] % g:
            raise ValueError(f"{name}: expected r a multiple of 1 + other_drives = {g} (the own speaker's "
                             f"channels, then each other speaker's), got shape {ref.shape}")
        return ref.reshape(*ref.shape[:-2], g, ref.shape[-2] // g, ref.shape[-1]).mean(axis=-2)

    def moments(self, x: np.ndarray, drive: np.ndarray | None) -> np.ndarray:
        """Time-averaged, scaled moments of prepared audio (:func:`poe.audio.transfer.frame_moments`;
        :func:`~poe.audio.transfer.averaged_moments` with other drives)."""
        if self.config.drives > 1:
            return kinds.averaged_moments(self.front_end, x, drive)
        return self.front_end.average(kinds.frame_moments(self.front_end, x, drive, self.config.kind))

    def features_from_moments(self, avg, *, inverse: str = "lapack") -> np.ndarray:
        """Feature vector(s) ``(..., dim)`` from time-averaged moments ``(..., rows, n_freqs)``
        (``inverse``: :func:`poe.audio.transfer.own_transfer`'s, with other drives)."""
        return kinds.features_from_moments(self.config.kind, np.asarray(avg), self._bg_ref, amin=self.config.amin,
                                           db=self.config.db, drives=self.config.drives, inverse=inverse)

    def features_from_power(self, power) -> np.ndarray:
        """Feature vector(s) from time-averaged clip power of the used mics (the power kinds).

        Parameters
        ----------
        power : (..., len(mics), n_freqs) float
            As :meth:`SpectralFrontEnd.mean_power` gives it.

        Returns
        -------
        features : (..., dim) float64
        """
        if self.config.needs_reference:
            raise ValueError(f"power: kind={self.config.kind!r} is computed from cross spectra with the "
                             "reference; use transform(clip, reference=...)")
        p = np.asarray(power, dtype=np.float64)
        if p.shape[-2:] != self._bg_power.shape:
            raise ValueError(
                f"power: expected shape (..., {self._bg_power.shape[0]}, {self._bg_power.shape[1]}), got {p.shape}"
            )
        if self.config.kind == "power":
            val = power_to_db(p, self.config.amin) if self.config.db else p
            out = val - self._bg_ref
            return out.reshape(*p.shape[:-2], -1)
        return self.features_from_moments(p)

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

    @property
    def background_transfer(self) -> np.ndarray | None:
        """The background's ``|H1|^2`` of the used mics, ``(len(mics), n_freqs)`` (read-only); None
        for the kinds without a reference."""
        return self._bg_transfer

    def feature_names(self) -> list[str]:
        """A name for every entry of the feature vector, in order (microphone-major): ``"mic<k>@<f>Hz"``
        (power), ``"rel:mic<k>@<f>Hz"`` (power_relative), ``"H1:..."`` and ``"coh:..."`` (transfer kinds),
        ``"rel:..."``, ``"cos:mic<k>-mic<ref>@..."`` and ``"sin:..."`` (relative)."""
        freqs = self.frequencies
        mics = self.config.mic_indices
        ref = mic_name(mics[0])
        prefixes = {"power": [""], "power_relative": ["rel:"], "transfer": ["H1:"],
                    "transfer+coherence": ["H1:", "coh:"], "relative": ["rel:", "cos:", "sin:"]}[self.config.kind]
        return [f"{p}{mic_name(m)}{f'-{ref}' if p in ('cos:', 'sin:') else ''}@{f:.1f}Hz"
                for m in mics for p in prefixes for f in freqs]

    def n_frames(self, n_samples: int) -> int:
        """Frames averaged for a clip of ``n_samples`` samples (46 for 4000 by default: H1 averages these)."""
        return self.front_end.n_frames(n_samples)

    def transform(self, clip, *, sr: int | None = None, reference=None) -> np.ndarray:
        """Feature vector of one clip.

        Parameters
        ----------
        clip : (n_channels, samples) int16 or float array
            All channels of the recording (``samples >= n_fft``).
        sr : int, optional
            Sample rate of the clip; must equal ``config.sr`` if given.
        reference : (r, samples) int16 or float array, optional
            The speaker drive recorded with the clip; required exactly for the reference kinds.

        Returns
        -------
        features : (dim,) float64
        """
        check_sample_rate(sr, self.config.sr, "clip sr")
        x = self.prepare(clip, "clip")
        drive = self.prepare_reference(reference, x.shape[-1])
        if drive is None:
            return self.features_from_power(self.front_end.mean_power(x))
        return self.features_from_moments(self.moments(x, drive))

    def transform_batch(self, clips, *, sr: int | None = None, reference=None) -> np.ndarray:
        """Feature vectors of a batch of clips of equal length.

        Parameters
        ----------
        clips : (batch, n_channels, samples) int16 or float array
        reference : (batch, r, samples) int16 or float array, optional
            The speaker drive of every clip; required exactly for the reference kinds.

        Returns
        -------
        features : (batch, dim) float64
        """
        check_sample_rate(sr, self.config.sr, "clips sr")
        x = self.prepare(clips, "clips", batch=True)
        drive = self.prepare_reference(reference, x.shape[-1], batch=True, batch_size=x.shape[0])
        if drive is None:
            return self.features_from_power(self.front_end.mean_power(x))
        out = np.empty((x.shape[0], self.dim))
        for s in range(0, x.shape[0], _CLIPS_PER_CHUNK):  # the complex frame moments stay small
            out[s : s + _CLIPS_PER_CHUNK] = self.features_from_moments(
                self.moments(x[s : s + _CLIPS_PER_CHUNK], drive[s : s + _CLIPS_PER_CHUNK]))
        return out

    __call__ = transform

    def __repr__(self) -> str:
        return (f"FeatureExtractor(kind={self.config.kind!r}, dim={self.dim}, mics={list(self.config.mic_indices)}, "
                f"config={self.config!r})")
