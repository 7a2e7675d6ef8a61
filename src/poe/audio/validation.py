"""The one validator of raw audio arrays in :mod:`poe.audio`.

Audio in poe is ``(channels, samples)`` (``(batch, channels, samples)`` for batches).
Recordings arrive either as ``int16`` (full scale 32768) or as floating point in ``[-1, 1]``;
:func:`as_float_audio` turns both into ``float64`` in ``[-1, 1]`` and rejects everything else
with a ``ValueError`` that says what was expected.  The rule is the same everywhere
(:func:`~poe.audio.average_spectrogram`, :class:`~poe.audio.FeatureExtractor`, the streaming
extractor, :func:`~poe.audio.mic_health`):

- ``int16`` is divided by 32768; other integer types, bool and complex are refused;
- float32/float64 must be finite and lie in ``[-1, 1]`` (a float array with ``|x| > 1`` is
  almost always an int16 recording cast to float without scaling);
- NaN/inf are refused naming where they are: the batch entries of a ``(batch, channels,
  samples)`` array (``clips: contains NaN or inf in samples [3, 17]``), the channels of a
  ``(channels, samples)`` clip (``clip: contains NaN or inf in channels [2]``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["INT16_FULL_SCALE", "as_float_audio", "check_sample_rate"]

#: int16 recordings are divided by this to lie in [-1, 1).
INT16_FULL_SCALE = 32768.0

_LIST_LIMIT = 10


def _index_list(indices) -> str:
    """``[3, 17]`` with at most 10 entries, then ``and N more``."""
    idx = [int(i) for i in indices]
    more = f" and {len(idx) - _LIST_LIMIT} more" if len(idx) > _LIST_LIMIT else ""
    return f"{idx[:_LIST_LIMIT]}{more}"


def _where_not_finite(arr: np.ndarray) -> str:
    """Where ``arr`` has NaN/inf, by its first axis: batch entries (3-D+), channels (2-D), positions (1-D)."""
    bad = ~np.isfinite(arr)
    if arr.ndim == 1:
        return f" at positions {_index_list(np.flatnonzero(bad))}"
    rows = np.flatnonzero(bad.reshape(arr.shape[0], -1).any(axis=1))
    return f" in {'channels' if arr.ndim == 2 else 'samples'} {_index_list(rows)}"


def _layout(ndim: int | None, n_channels: int | None) -> str:
    ch = "channels" if n_channels is None else str(n_channels)
    if ndim is None:
        return "(..., samples)"
    return f"({ch}, samples)" if ndim == 2 else f"(batch, {ch}, samples)"


def as_float_audio(
    audio,
    name: str = "audio",
    *,
    ndim: int | None = 2,
    n_channels: int | None = None,
    min_samples: int = 1,
    layout: str | None = None,
) -> np.ndarray:
    """Validate audio and return it as ``float64`` in ``[-1, 1]``.

    Parameters
    ----------
    audio : (channels, samples) int16 or float array, or (batch, channels, samples) if ``ndim=3``
        ``int16`` is scaled by ``1 / 32768``; ``float32``/``float64`` must already lie in ``[-1, 1]``.
    name : str
        What the array is called in error messages.
    ndim : {2, 3} or None
        Expected number of dimensions (``None``: any ``(..., samples)`` with at least one axis).
    n_channels : int, optional
        Required size of the channel axis (axis ``-2``).
    min_samples : int
        Required minimum size of the sample axis (axis ``-1``).
    layout : str, optional
        Shape description quoted in errors (default ``"(channels, samples)"``).

    Returns
    -------
    audio : ndarray of float64, same shape

    Raises
    ------
    ValueError
        Wrong number of dimensions or channels, too few samples, an unsupported dtype
        (other integers, bool, complex), NaN/inf (naming the batch entries or channels), or
        float samples outside ``[-1, 1]``.
    """
    if layout is None:
        layout = _layout(ndim, n_channels)
    arr = np.asarray(audio)
    if (arr.ndim != ndim) if ndim is not None else arr.ndim < 1:
        raise ValueError(f"{name}: expected shape {layout}, got {arr.shape}")
    if n_channels is not None and (arr.ndim < 2 or arr.shape[-2] != n_channels):
        raise ValueError(
            f"{name}: expected shape {layout} with {n_channels} channels, got {arr.shape}"
        )
    if arr.shape[-1] < min_samples:
        raise ValueError(
            f"{name}: expected at least {min_samples} samples (shape {layout}), got {arr.shape}"
        )
    if arr.dtype == np.int16:
        return arr.astype(np.float64) / INT16_FULL_SCALE
    if arr.dtype.kind != "f":
        raise ValueError(
            f"{name}: expected int16 or float32/float64 audio in [-1, 1], got dtype {arr.dtype}"
        )
    arr = arr.astype(np.float64, copy=False)
    peak = max(-arr.min(), arr.max()) if arr.size else 0.0  # NaN and inf propagate
    if not peak <= 1.0:
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: contains NaN or inf{_where_not_finite(arr)}")
        raise ValueError(
            f"{name}: float audio must lie in [-1, 1], got max |x| = {peak:.6g} "
            "(pass int16 recordings as int16 so they are scaled by 1/32768)"
        )
    return arr


def check_sample_rate(sr, expected: int, name: str = "sr") -> None:
    """Raise unless ``sr`` is None or equals ``expected`` (Hz).

    Raises
    ------
    TypeError
        ``sr`` is not a number.
    ValueError
        ``sr`` differs from ``expected``.
    """
    if sr is None:
        return
    if isinstance(sr, bool) or not isinstance(sr, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name}: expected a sample rate in Hz, got {sr!r}")
    if float(sr) != float(expected):
        raise ValueError(f"{name}: sample rate {sr} Hz does not match the configured {expected} Hz")
