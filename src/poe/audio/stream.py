"""Streaming features for live use: feed audio blocks, get a feature vector per hop.

:class:`StreamingFeatureExtractor` keeps the latest audio and returns, every
``hop_seconds``, the feature vector of the latest ``clip_s`` window, the
same vector :meth:`FeatureExtractor.transform` gives for those samples: both use the
extractor's :class:`~poe.audio.SpectralFrontEnd` (``extractor.front_end``) and its public
:meth:`~FeatureExtractor.prepare` / :meth:`~FeatureExtractor.features_from_power`.

With ``reuse_frames=True`` (default) the output hop is rounded to a whole number of
FFT hops (1/30 s at 16 kHz with hop 84 -> 6 * 84 = 504 samples, 31.5 ms), so every
window starts on one global frame grid: each FFT frame is computed once and kept in a
ring buffer of the last ``n_frames`` frame spectra; a window's feature is their mean.
With ``reuse_frames=False`` the hop is ``round(hop_seconds * sr)`` samples exactly and
each window is computed from a ring buffer of raw samples.

Kinds that need the speaker drive (``transfer``, ``transfer+coherence``, ``relative``) take the
reference channels with every block (``push(block, reference=ref_block)``, as many samples); the
ring then holds each frame's cross-spectral moments (:func:`poe.audio.transfer.frame_moments`),
whose mean over the window is exactly the batch extractor's Welch average.

Per window the reference kinds (with ``reuse_frames``) do only what changed: each hop's frame
moments are written straight into the ring (:func:`poe.audio.transfer.moments_from_spectrum`),
and only the rows the features read are formed and averaged (:func:`poe.audio.transfer.feature_rows`:
not the microphones' ``|Y|^2`` for ``"transfer"``). Every feature keeps the bits of the plain
``front_end.average(ring)`` (tests/audio/test_stream_bits.py; ``benchmarks/stream_features.py``).
"""

from __future__ import annotations

import numpy as np

from . import transfer as kinds
from .features import FeatureExtractor
from .frontend import frame_count

__all__ = ["StreamingFeatureExtractor"]


class _Ring:
    """Keeps the last ``capacity`` entries along axis 1 of a ``(rows, capacity, *tail)`` array."""

    def __init__(self, rows: int, capacity: int, tail: tuple[int, ...] = (), dtype=np.float64) -> None:
        self.data = np.zeros((rows, capacity, *tail), dtype=dtype)
        self.capacity = capacity
        self.pos = 0  # next write position
        self.count = 0

    def write(self, x: np.ndarray) -> None:
        n = x.shape[1]
        if n >= self.capacity:
            self.data[:] = x[:, n - self.capacity :]
            self.pos = 0
        else:
            end = self.pos + n
            if end <= self.capacity:
                self.data[:, self.pos : end] = x
            else:
                first = self.capacity - self.pos
                self.data[:, self.pos :] = x[:, :first]
                self.data[:, : n - first] = x[:, first:]
            self.pos = end % self.capacity
        self.count = min(self.capacity, self.count + n)

    def ordered(self) -> np.ndarray:
        """Contents oldest first (a copy when wrapped)."""
        if self.pos == 0:
            return self.data
        return np.concatenate([self.data[:, self.pos :], self.data[:, : self.pos]], axis=1)

    def slots(self, n: int) -> np.ndarray | None:
        """The next ``n`` slots as a view ``(rows, n, *tail)`` to fill in place (then :meth:`advance`),
        or None where they wrap around (or ``n`` fills the ring)."""
        if n >= self.capacity or self.pos + n > self.capacity:
            return None
        return self.data[:, self.pos : self.pos + n]

    def advance(self, n: int) -> None:
        """Count the ``n`` slots of :meth:`slots` as written."""
        self.pos = (self.pos + n) % self.capacity
        self.count = min(self.capacity, self.count + n)

    def clear(self) -> None:
        self.pos = 0
        self.count = 0


class StreamingFeatureExtractor:
    """Feature vectors of the latest window of a live multi-channel stream.

    Parameters
    ----------
    extractor : FeatureExtractor
        Holds config and background.
    hop_seconds : float
        Time between outputs (default 1/30 s); see the module doc for rounding.
    window_seconds : float, optional
        Window length (default ``extractor.config.clip_s``, 0.25 s).
    reuse_frames : bool
        Compute every FFT frame once (default True).
    inverse : {"lapack", "adjugate"}
        With other drives (``kind="transfer"``, ``other_drives > 0``): how the drives' matrices are
        inverted per window (:func:`poe.audio.transfer.own_transfer`). ``"lapack"`` (default) gives
        the batch extractor's bits; ``"adjugate"`` (opt-in, at most 3 drives) is cheaper and equal to
        rounding only (about 1e-12 dB).

    Attributes
    ----------
    hop_samples : int
        Samples between outputs.
    window_samples : int
        Samples per window; with ``reuse_frames`` the span its frames cover
        (``(n_frames - 1) * hop_length + n_fft``: 3948 for a 0.25 s window by default,
        whose last 52 samples no frame uses).
    latest : (dim,) float64 or None
        The most recent feature vector.
    latest_end : int or None
        Stream position (samples since start/reset, exclusive) where the latest window ends.
    """

    def __init__(
        self,
        extractor: FeatureExtractor,
        hop_seconds: float = 1 / 30,
        *,
        window_seconds: float | None = None,
        reuse_frames: bool = True,
        inverse: str = "lapack",
    ) -> None:
        if not isinstance(extractor, FeatureExtractor):
            raise TypeError(f"extractor: expected a FeatureExtractor, got {type(extractor).__name__}")
        c = extractor.config
        if not float(hop_seconds) > 0:
            raise ValueError(f"hop_seconds: expected a positive float, got {hop_seconds!r}")
        window_seconds = c.clip_s if window_seconds is None else float(window_seconds)
        self.window_samples = int(round(window_seconds * c.sr))
        if self.window_samples < c.n_fft:
            raise ValueError(
                f"window_seconds: expected at least n_fft / sr = {c.n_fft / c.sr:.4g} s, got {window_seconds!r}"
            )
        if inverse not in kinds.INVERSES:
            raise ValueError(f"inverse: expected one of {kinds.INVERSES}, got {inverse!r}")
        self.inverse = inverse
        self.extractor = extractor
        self.reuse_frames = bool(reuse_frames)
        hop = float(hop_seconds) * c.sr
        if self.reuse_frames:
            steps = max(1, int(round(hop / c.hop_length)))
            self.hop_samples = steps * c.hop_length
            self._frames_per_window = frame_count(self.window_samples, c.n_fft, c.hop_length)
            # samples actually covered by the window's frames (3948 of 4000 by default)
            self.window_samples = (self._frames_per_window - 1) * c.hop_length + c.n_fft
            self._unit_step = steps
            self._first_emit = self._frames_per_window
        else:
            self.hop_samples = max(1, int(round(hop)))
            self._unit_step = self.hop_samples
            self._first_emit = self.window_samples
        self._n_mics = len(c.mic_indices)
        self._needs_ref = extractor.needs_reference
        self._drives = c.drives if self._needs_ref else 0
        self._raw_rows = self._n_mics + self._drives  # the drive(s) kept as more raw rows
        self.reset()

    @property
    def hop_seconds(self) -> float:
        """The hop actually used, in seconds."""
        return self.hop_samples / self.extractor.config.sr

    def reset(self) -> None:
        """Forget all audio (e.g. after a gap in the stream)."""
        c = self.extractor.config
        if self.reuse_frames:
            rows = kinds.n_rows(c.kind, self._n_mics, max(self._drives, 1))
            dtype = np.complex128 if self._needs_ref else np.float64
            self._ring = _Ring(rows, self._frames_per_window, (c.n_freqs,), dtype)
            self._pending = np.zeros((self._raw_rows, 0))
            # the rows the features read (the others stay 0 in the window's average)
            self._avg = np.zeros((rows, c.n_freqs), dtype)
            self._avg_rows = kinds.feature_rows(c.kind, self._n_mics, max(self._drives, 1))
            # the |Y_m|^2 rows (kinds.feature_rows leaves them out for "transfer" and "relative") are
            # then neither formed nor written: the ring's memory traffic is that of the rows used
            g2 = max(self._drives, 1) ** 2
            self._power_rows = any(b.start <= g2 < b.stop for b in self._avg_rows)
            self._in_ring = 0  # units of the last _new_units already written into the ring
        else:
            self._ring = _Ring(self._raw_rows, self.window_samples)
        self._units_done = 0
        self._next_emit = self._first_emit
        self.samples_seen = 0
        self.latest: np.ndarray | None = None
        self.latest_end: int | None = None

    def _raw(self, x: np.ndarray, drive: np.ndarray | None) -> np.ndarray:
        """The pending samples, then ``x`` (mics, n) and the drive(s): (raw rows, pending + n)."""
        p, n, m = self._pending.shape[1], x.shape[1], self._n_mics
        buf = np.empty((self._raw_rows, p + n))
        buf[:, :p] = self._pending
        buf[:m, p:] = x
        if drive is not None:
            buf[m:, p:] = drive.reshape(self._drives, -1)
        return buf

    def _new_units(self, x: np.ndarray, drive: np.ndarray | None) -> np.ndarray:
        """Frame moments (rows, n, n_freqs) or raw samples (raw rows, n) that ``x`` and ``drive`` complete.

        With the reference kinds and ``reuse_frames``, moments that fit before the next window
        without wrapping are written into the ring directly (``self._in_ring`` of them)."""
        self._in_ring = 0
        if not self.reuse_frames:
            if drive is not None:
                x = np.concatenate([x, drive.reshape(self._drives, -1)], axis=0)
            return x
        c = self.extractor.config
        buf = self._raw(x, drive)
        n = frame_count(buf.shape[1], c.n_fft, c.hop_length)
        if n == 0:
            self._pending = buf
            return np.zeros((self._ring.data.shape[0], 0, c.n_freqs), self._ring.data.dtype)
        fe = self.extractor.front_end
        if self._needs_ref:  # the n whole frames of buf; the same values as kinds.frame_moments
            view = self._ring.slots(n) if n <= self._next_emit - self._units_done else None
            units = kinds.moments_from_spectrum(fe.frame_spectrum(buf), self._n_mics, c.kind, out=view,
                                                power=self._power_rows or view is None)
            if view is not None:
                self._ring.advance(n)
                self._in_ring = n
        else:
            units = fe.frame_power(buf)
        self._pending = buf[:, n * c.hop_length :].copy()
        return units

    def _mics_and_drive(self, raw: np.ndarray):
        """Raw rows (mics + drives, n) -> mics (M, n) and the drive (n,) or drives (G, n)."""
        m = self._n_mics
        return raw[:m], (raw[m] if self._drives == 1 else raw[m:])

    def _emit(self) -> np.ndarray:
        fx = self.extractor
        if self.reuse_frames and self._needs_ref:
            # front_end.average of the ring's frame moments (rows, frames, n_freqs), formed as
            # mean(axis=-2) * scale forms it (the same sums and divisions) for the rows the features use
            avg, data = self._avg, self._ring.data
            for rows in self._avg_rows:
                np.add.reduce(data[rows], axis=1, out=avg[rows])
            np.true_divide(avg, np.intp(data.shape[1]), out=avg, casting="unsafe")
            np.multiply(avg, fx.front_end.scale, out=avg)
            return fx.features_from_moments(avg, inverse=self.inverse)
        if self.reuse_frames:  # the ring holds the window's unscaled frame powers (rows, frames, n_freqs)
            avg = fx.front_end.average(self._ring.data)
        elif self._needs_ref:
            avg = fx.moments(*self._mics_and_drive(self._ring.ordered()))
        else:
            avg = fx.front_end.mean_power(self._ring.ordered())
        return fx.features_from_moments(avg, inverse=self.inverse) if self._needs_ref else fx.features_from_power(avg)

    def push(self, block, reference=None) -> list[np.ndarray]:
        """Add audio and return the feature vectors of all windows completed by it.

        Parameters
        ----------
        block : (n_channels, n) int16 or float array
            The next ``n >= 0`` samples of every channel.
        reference : (r, n) int16 or float array, optional
            The speaker drive of the same ``n`` samples; required exactly for the reference kinds.

        Returns
        -------
        features : list of (dim,) float64
            Oldest first; empty until the first full window and between hops.
        """
        x = self.extractor.prepare(block, "block", min_samples=0)
        drive = self.extractor.prepare_reference(reference, x.shape[-1])
        self.samples_seen += x.shape[1]
        units = self._new_units(x, drive)
        out = []
        pos, n = 0, units.shape[1]
        while pos < n:
            take = min(self._next_emit - self._units_done, n - pos)
            if pos >= self._in_ring:  # (units written into the ring by _new_units are there already)
                self._ring.write(units[:, pos : pos + take])
            pos += take
            self._units_done += take
            if self._units_done == self._next_emit:
                out.append(self._emit())
                self._next_emit += self._unit_step
                self.latest_end = self._window_end()
        if out:
            self.latest = out[-1]
        return out

    def _window_end(self) -> int:
        """Stream position where the window just emitted ends."""
        if self.reuse_frames:
            c = self.extractor.config
            first_frame = self._units_done - self._frames_per_window
            return first_frame * c.hop_length + self.window_samples
        return self._units_done
