"""Feature kinds: the paper's power and the excitation-referenced (speaker drive) features.

Every kind is computed in two steps shared by the batch and the streaming extractor:

1. :func:`frame_moments`: per-frame, unscaled spectral products of the front end's frames
   (:meth:`~poe.audio.SpectralFrontEnd.frame_spectrum`), shape ``(..., rows, n_frames, n_freqs)``;
2. the front end's time average (:meth:`~poe.audio.SpectralFrontEnd.average`: mean over frames,
   times the one-sided density scale), then :func:`features_from_moments`.

Rows for ``M`` used microphones and the drive ``x`` (the mean of the ``reference`` channels):

- power kinds (``"power"``, ``"power_relative"``): ``|Y_m|^2`` (M rows, real, exactly the power path
  of the paper's features);
- transfer kinds: ``|X|^2`` (1 row), ``|Y_m|^2`` (M), ``conj(X) Y_m`` (M) and, for ``"relative"``,
  ``conj(Y_m) Y_ref`` for every used microphone, ``ref`` being the first used one (M rows): complex.

Averaged, these are Welch's estimates ``S_xx``, ``S_yy``, ``S_xy`` and ``S_{y_m y_ref}`` in the
convention of :func:`scipy.signal.csd` (``csd(x, y)`` averages ``conj(X) Y``), from which

- ``H1 = S_xy / S_xx`` (the transfer function from drive to microphone, unbiased by noise
  uncorrelated with the drive) and ``gamma^2 = |S_xy|^2 / (S_xx S_yy)`` (the coherence, in [0, 1]);
- ``transfer``: ``10 log10 |H1|^2 - 10 log10 |H1_background|^2`` per microphone and bin;
- ``transfer+coherence``: that block, then ``gamma^2`` per microphone and bin;
- ``relative``: the transfer block minus its mean over microphones (per bin), then
  ``cos`` and ``sin`` of ``angle(S_{y_m y_ref})`` (the PHAT-weighted cross spectrum
  ``S / |S|``; for ``ref`` itself the constants 1 and 0);
- ``power_relative``: the paper's dB power re background minus its mean over microphones.

The vector is microphone-major for every kind: all values of the first used microphone (its
``blocks_per_mic`` blocks of ``n_freqs`` bins, e.g. ``[H1 dB, coherence]``), then the next, so that
a model can treat one microphone's features as one group (POE-M's microphone dropout).
"""

from __future__ import annotations

import numpy as np

from .spectrogram import power_to_db

__all__ = ["KINDS", "REFERENCE_KINDS", "needs_reference", "kind_dim", "blocks_per_mic", "n_rows", "frame_moments",
           "features_from_moments", "level_from_moments", "power_from_moments", "coherence_from_moments"]

#: Every feature kind (``FeatureConfig.kind``); ``"power"`` is the paper's and the default.
KINDS = ("power", "transfer", "transfer+coherence", "relative", "power_relative")
#: Kinds that need the speaker drive (the ``reference`` channels) next to every clip.
REFERENCE_KINDS = frozenset({"transfer", "transfer+coherence", "relative"})

# S_xx below this (full-scale^2 / Hz) counts as a silent drive: H1 is then 0 in that bin.
_TINY = 1e-30


def needs_reference(kind: str) -> bool:
    """Whether feature ``kind`` needs the speaker drive next to the clip."""
    return kind in REFERENCE_KINDS


def blocks_per_mic(kind: str) -> int:
    """Blocks of ``n_freqs`` values per microphone: 1, 2 (transfer+coherence) or 3 (relative: level, cos, sin)."""
    return {"transfer+coherence": 2, "relative": 3}.get(kind, 1)


def kind_dim(kind: str, n_mics: int, n_freqs: int) -> int:
    """Feature length of ``kind`` for ``n_mics`` used microphones and ``n_freqs`` bins."""
    return blocks_per_mic(kind) * n_mics * n_freqs


def n_rows(kind: str, n_mics: int) -> int:
    """Rows of :func:`frame_moments` for ``kind`` and ``n_mics`` microphones."""
    if not needs_reference(kind):
        return n_mics
    return 1 + 2 * n_mics + (n_mics if kind == "relative" else 0)


def frame_moments(front_end, y: np.ndarray, x: np.ndarray | None, kind: str) -> np.ndarray:
    """Per-frame unscaled spectral products of one kind (see the module doc for the rows).

    Parameters
    ----------
    front_end : SpectralFrontEnd
    y : (..., M, samples) float64
        The used microphones, validated (:meth:`~poe.audio.FeatureExtractor.prepare`).
    x : (..., samples) float64 or None
        The drive (mean of the reference channels), same samples; ``None`` for the power kinds.

    Returns
    -------
    moments : (..., rows, n_frames, n_freqs)
        float64 for the power kinds (``front_end.frame_power(y)``), complex128 for the others.
    """
    if not needs_reference(kind):
        return front_end.frame_power(y)
    # One framing and FFT of the microphones and the drive together (per row the same values as two
    # calls), and the products written into one preallocated array (no concatenation copies).
    spec = front_end.frame_spectrum(np.concatenate([y, x[..., None, :]], axis=-2))
    Y, X = spec[..., :-1, :, :], spec[..., -1:, :, :]   # (..., M, T, F), (..., 1, T, F)
    m = Y.shape[-3]
    out = np.empty((*Y.shape[:-3], n_rows(kind, m), *Y.shape[-2:]), np.complex128)
    for rows, z in ((slice(0, 1), X), (slice(1, 1 + m), Y)):
        p = z.real**2
        p += z.imag**2
        out[..., rows, :, :] = p
    np.multiply(np.conj(X), Y, out=out[..., 1 + m : 1 + 2 * m, :, :])
    if kind == "relative":
        np.multiply(np.conj(Y), Y[..., :1, :, :], out=out[..., 1 + 2 * m :, :, :])
    return out


def _split(avg: np.ndarray, n_mics: int):
    sxx = avg[..., 0:1, :].real
    syy = avg[..., 1 : 1 + n_mics, :].real
    sxy = avg[..., 1 + n_mics : 1 + 2 * n_mics, :]
    return sxx, syy, sxy


def level_from_moments(kind: str, avg: np.ndarray, n_mics: int) -> np.ndarray:
    """The level that a kind compares with the background's, ``(..., M, n_freqs)`` float64:
    the power ``S_yy`` for the power kinds, ``|H1|^2 = |S_xy|^2 / S_xx^2`` for the others."""
    if not needs_reference(kind):
        return np.asarray(avg, dtype=np.float64)
    sxx, _, sxy = _split(avg, n_mics)
    mag2 = sxy.real**2 + sxy.imag**2
    return np.where(sxx > _TINY, mag2 / np.maximum(sxx, _TINY) ** 2, 0.0)


def power_from_moments(kind: str, avg: np.ndarray, n_mics: int) -> np.ndarray:
    """The microphones' time-averaged power ``S_yy``, ``(..., M, n_freqs)`` float64, of any kind."""
    if not needs_reference(kind):
        return np.asarray(avg, dtype=np.float64)
    return _split(avg, n_mics)[1].copy()


def coherence_from_moments(avg: np.ndarray, n_mics: int) -> np.ndarray:
    """Magnitude-squared coherence ``|S_xy|^2 / (S_xx S_yy)`` of a transfer kind, ``(..., M, n_freqs)``
    in [0, 1] (0 where the drive or the microphone is silent)."""
    sxx, syy, sxy = _split(avg, n_mics)
    den = sxx * syy
    mag2 = sxy.real**2 + sxy.imag**2
    return np.clip(np.where(den > _TINY**2, mag2 / np.maximum(den, _TINY**2), 0.0), 0.0, 1.0)


def _phat(cross: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cos and sin of the phase of ``cross`` (PHAT: ``cross / |cross|``); (1, 0) where it is 0."""
    mag = np.abs(cross)
    ok = mag > 0
    safe = np.where(ok, mag, 1.0)
    return np.where(ok, cross.real / safe, 1.0), np.where(ok, cross.imag / safe, 0.0)


def features_from_moments(kind: str, avg: np.ndarray, background_ref: np.ndarray, *, amin: float,
                          db: bool = True) -> np.ndarray:
    """Feature vector(s) from time-averaged moments (:func:`frame_moments`, averaged and scaled).

    Parameters
    ----------
    kind : str
    avg : (..., rows, n_freqs)
        Averaged moments of M microphones.
    background_ref : (M, n_freqs) float64
        The background's level as subtracted: dB of :func:`level_from_moments` of the background
        (linear power for ``kind="power"`` with ``db=False``).
    amin : float
        Floor of the level before the logarithm.

    Returns
    -------
    features : (..., dim) float64
    """
    n_mics = background_ref.shape[0]
    level = level_from_moments(kind, avg, n_mics)
    if level.shape[-2:] != background_ref.shape:
        raise ValueError(f"moments: expected shape (..., {n_rows(kind, n_mics)}, {background_ref.shape[1]}) "
                         f"for kind={kind!r}, got {np.shape(avg)}")
    val = power_to_db(level, amin) if db else level
    out = val - background_ref
    lead = out.shape[:-2]
    if kind in ("relative", "power_relative"):
        out = out - out.mean(axis=-2, keepdims=True)
    blocks = [out]
    if kind == "transfer+coherence":
        blocks.append(coherence_from_moments(avg, n_mics))
    elif kind == "relative":
        cos, sin = _phat(avg[..., 1 + 2 * n_mics :, :])
        cos[..., 0, :], sin[..., 0, :] = 1.0, 0.0  # the reference microphone against itself
        blocks += [cos, sin]
    if len(blocks) == 1:
        return out.reshape(*lead, -1)
    return np.stack(blocks, axis=-2).reshape(*lead, -1)  # (..., M, blocks, F): microphone-major
