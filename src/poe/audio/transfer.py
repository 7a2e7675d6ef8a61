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

With ``G = 1 + other_drives`` drives (:attr:`FeatureConfig.other_drives`: the own speaker's, then
every other speaker a gripper's microphones hear, ``kind="transfer"`` only) the transfer rows are
``conj(X_a) X_b`` for every pair of drives (``G * G`` rows, ``a``-major), ``|Y_m|^2`` (M) and
``conj(X_a) Y_m`` (``G * M``, ``a``-major); for ``G = 1`` that is exactly the layout above.

Averaged, these are Welch's estimates ``S_xx``, ``S_yy``, ``S_xy`` and ``S_{y_m y_ref}`` in the
convention of :func:`scipy.signal.csd` (``csd(x, y)`` averages ``conj(X) Y``), from which

- ``H1 = S_xy / S_xx`` (the transfer function from drive to microphone, unbiased by noise
  uncorrelated with the drive) and ``gamma^2 = |S_xy|^2 / (S_xx S_yy)`` (the coherence, in [0, 1]);
- ``transfer``: ``10 log10 |H1|^2 - 10 log10 |H1_background|^2`` per microphone and bin; with
  ``G > 1`` drives ``H1`` is the own drive's entry of the multiple-input / single-output estimate
  ``H = S_xx^{-1} S_xy`` per bin (``S_xx`` the ``G x G`` cross-spectral matrix of the drives; Bendat &
  Piersol, *Random Data*, ch. 7): the other speakers' sound at the microphone is explained by their
  drives instead of being left in the residual, so it neither biases nor adds variance to the own
  path beyond what ``G - 1`` more unknowns per bin cost (:func:`own_transfer`: ``S_xx`` inverted
  as the drives' coherence matrix; a silent drive in a bin drops out);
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
           "features_from_moments", "level_from_moments", "power_from_moments", "coherence_from_moments",
           "own_transfer", "averaged_moments", "moments_from_spectrum", "feature_rows",
           "first_row_of_inverse", "INVERSES"]

#: Every feature kind (``FeatureConfig.kind``); ``"power"`` is the paper's and the default.
KINDS = ("power", "transfer", "transfer+coherence", "relative", "power_relative")
#: Kinds that need the speaker drive (the ``reference`` channels) next to every clip.
REFERENCE_KINDS = frozenset({"transfer", "transfer+coherence", "relative"})

#: How :func:`own_transfer` inverts the drives' coherence matrices (``"lapack"``: the default).
INVERSES = ("lapack", "adjugate")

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


def n_rows(kind: str, n_mics: int, drives: int = 1) -> int:
    """Rows of :func:`frame_moments` for ``kind``, ``n_mics`` microphones and ``drives`` drives."""
    if not needs_reference(kind):
        return n_mics
    return drives * drives + (1 + drives) * n_mics + (n_mics if kind == "relative" else 0)


def frame_moments(front_end, y: np.ndarray, x: np.ndarray | None, kind: str) -> np.ndarray:
    """Per-frame unscaled spectral products of one kind (see the module doc for the rows).

    Parameters
    ----------
    front_end : SpectralFrontEnd
    y : (..., M, samples) float64
        The used microphones, validated (:meth:`~poe.audio.FeatureExtractor.prepare`).
    x : (..., samples) or (..., G, samples) float64, or None
        The drive (mean of the reference channels), or ``G`` drives (own first, ``other_drives``),
        same samples; ``None`` for the power kinds.

    Returns
    -------
    moments : (..., rows, n_frames, n_freqs)
        float64 for the power kinds (``front_end.frame_power(y)``), complex128 for the others.
    """
    if not needs_reference(kind):
        return front_end.frame_power(y)
    xs = x if x.ndim == y.ndim else x[..., None, :]
    # One framing and FFT of the microphones and the drives together (per row the same values as
    # separate calls), and the products written into one preallocated array (no concatenation copies).
    spec = front_end.frame_spectrum(np.concatenate([y, xs], axis=-2))
    return moments_from_spectrum(spec, y.shape[-2], kind)


def moments_from_spectrum(spec: np.ndarray, n_mics: int, kind: str, out: np.ndarray | None = None, *,
                          power: bool = True) -> np.ndarray:
    """:func:`frame_moments` from the frame spectra of the microphones and the drives.

    Parameters
    ----------
    spec : (..., M + G, n_frames, n_freqs) complex128
        :meth:`~poe.audio.SpectralFrontEnd.frame_spectrum` of the ``M = n_mics`` microphones, then the
        ``G`` drives (a reference kind's).
    out : (..., rows, n_frames, n_freqs) complex128, optional
        Where to write the moments (e.g. a view of a ring buffer).
    power : bool
        Write the microphones' ``|Y_m|^2`` rows (default); False leaves those rows of ``out`` as they
        are (a streaming extractor whose kind never reads them, :func:`feature_rows`).

    Returns
    -------
    moments : (..., rows, n_frames, n_freqs) complex128
    """
    if not needs_reference(kind):
        raise ValueError(f"kind: expected one of {sorted(REFERENCE_KINDS)} (the power kinds are frame_power), "
                         f"got {kind!r}")
    m = n_mics
    g = spec.shape[-3] - m
    Y, X = spec[..., :m, :, :], spec[..., m:, :, :]   # (..., M, T, F), (..., G, T, F)
    shape = (*Y.shape[:-3], n_rows(kind, m, g), *Y.shape[-2:])
    if out is None:
        if not power:
            raise ValueError("power=False: needs out= (the |Y_m|^2 rows would be left uninitialised)")
        out = np.empty(shape, np.complex128)
    elif out.shape != shape or out.dtype != np.complex128:
        raise ValueError(f"out: expected a complex128 array of shape {shape}, got {out.dtype} {out.shape}")
    lead, tf = Y.shape[:-3], Y.shape[-2:]
    cx = np.conj(X)[..., :, None, :, :]                # (..., G, 1, T, F)
    if g == 1:
        p = X.real**2
        p += X.imag**2
        out[..., :1, :, :] = p
    else:  # row a * G + b: conj(X_a) X_b (one broadcast product: the same values as row by row)
        np.multiply(cx, X[..., None, :, :, :], out=out[..., : g * g, :, :].reshape(*lead, g, g, *tf))
    if power:
        p = Y.real**2
        p += Y.imag**2
        out[..., g * g : g * g + m, :, :] = p
    lo = g * g + m  # row lo + a * M + k: conj(X_a) Y_k
    np.multiply(cx, Y[..., None, :, :, :], out=out[..., lo : lo + g * m, :, :].reshape(*lead, g, m, *tf))
    if kind == "relative":
        np.multiply(np.conj(Y), Y[..., :1, :, :], out=out[..., lo + g * m :, :, :])
    return out


def feature_rows(kind: str, n_mics: int, drives: int = 1) -> tuple[slice, ...]:
    """Row blocks of the moments (:func:`frame_moments`) that :func:`features_from_moments` may read.

    The rows outside (``S_yy`` of ``"transfer"`` and ``"relative"``) may hold anything, NaN included:
    a streaming extractor need not form or average them.  ``(slice(0, n_mics),)`` for the power kinds.

    Returns
    -------
    blocks : tuple of slice
        ``(slice(0, G*G), slice(G*G + M, rows))`` for ``"transfer"`` and ``"relative"``,
        ``(slice(0, rows),)`` for ``"transfer+coherence"``.
    """
    if not needs_reference(kind):
        return (slice(0, n_mics),)
    g2 = drives * drives
    rows = n_rows(kind, n_mics, drives)
    if kind == "transfer+coherence":
        return (slice(0, rows),)
    return (slice(0, g2), slice(g2 + n_mics, rows))


def averaged_moments(front_end, y: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """``front_end.average(frame_moments(front_end, y, xs, "transfer"))`` of ``G > 1`` drives, formed
    as per-bin matrix products over the frames (no per-frame product rows; equal to rounding).

    Parameters
    ----------
    y : (..., M, samples) float64
    xs : (..., G, samples) float64

    Returns
    -------
    avg : (..., G*G + M + G*M, n_freqs) complex128
    """
    m, g = y.shape[-2], xs.shape[-2]
    spec = front_end.frame_spectrum(np.concatenate([y, xs], axis=-2))      # (..., M+G, T, F)
    s = np.moveaxis(spec, -1, -3)                                            # (..., F, M+G, T)
    c = np.matmul(np.conj(s[..., m:, :]), np.swapaxes(s, -1, -2))           # (..., F, G, M+G)
    lead, f, n_frames = spec.shape[:-3], spec.shape[-1], spec.shape[-2]
    out = np.empty((*lead, n_rows("transfer", m, g), f), np.complex128)
    out[..., : g * g, :] = np.moveaxis(c[..., m:], -3, -1).reshape(*lead, g * g, f)
    out[..., g * g : g * g + m, :] = (spec[..., :m, :, :].real ** 2 + spec[..., :m, :, :].imag ** 2).sum(axis=-2)
    out[..., g * g + m :, :] = np.moveaxis(c[..., :m], -3, -1).reshape(*lead, g * m, f)
    out *= front_end.scale / n_frames
    return out


def _split(avg: np.ndarray, n_mics: int, drives: int = 1):
    """``S_xx`` (..., G*G, F), ``S_yy`` (..., M, F) real and ``S_xy`` (..., G*M, F) of averaged moments."""
    g2 = drives * drives
    sxx = avg[..., :g2, :]
    syy = avg[..., g2 : g2 + n_mics, :].real
    sxy = avg[..., g2 + n_mics : g2 + n_mics + drives * n_mics, :]
    return (sxx.real if drives == 1 else sxx), syy, sxy


def _check_inverse(inverse) -> None:
    if inverse not in INVERSES:
        raise ValueError(f"inverse: expected one of {INVERSES}, got {inverse!r}")


def first_row_of_inverse(a: np.ndarray) -> np.ndarray:
    """Row 0 of ``inv(a)`` per matrix by the adjugate (closed form, no pivoting), ``G <= 3``.

    For the drives' unit-diagonal coherence matrices (:func:`own_transfer`); equal to
    ``numpy.linalg.inv(a)[..., 0, :]`` to rounding, not bit for bit.

    Parameters
    ----------
    a : (..., G, G) complex or float, G in 1..3

    Returns
    -------
    row : (..., G)

    Raises
    ------
    numpy.linalg.LinAlgError
        A singular matrix (determinant 0), as ``numpy.linalg.inv`` raises.
    """
    a = np.asarray(a)
    if a.ndim < 2 or a.shape[-2] != a.shape[-1] or not 1 <= a.shape[-1] <= 3:
        raise ValueError(f"a: expected shape (..., G, G) with G in 1..3, got {a.shape}")
    g = a.shape[-1]
    m = np.moveaxis(a, (-2, -1), (0, 1))               # m[i, j]: (...,) each
    row = np.empty(a.shape[:-1], np.result_type(a.dtype, np.float64))
    cof = np.moveaxis(row, -1, 0)                       # cof[j]: the cofactor of a[j, 0]
    if g == 1:
        cof[0] = 1.0
    elif g == 2:
        cof[0], cof[1] = m[1, 1], -m[0, 1]
    else:
        np.subtract(m[1, 1] * m[2, 2], m[1, 2] * m[2, 1], out=cof[0])
        np.subtract(m[0, 2] * m[2, 1], m[0, 1] * m[2, 2], out=cof[1])
        np.subtract(m[0, 1] * m[1, 2], m[0, 2] * m[1, 1], out=cof[2])
    det = m[0, 0] * cof[0]                              # expansion along the first column
    for j in range(1, g):
        det += m[j, 0] * cof[j]
    if not det.all():
        raise np.linalg.LinAlgError("Singular matrix")
    row /= det[..., None]
    return row


def own_transfer(avg: np.ndarray, n_mics: int, drives: int, *, inverse: str = "lapack") -> np.ndarray:
    """The own drive's ``H`` (..., M, F) complex of the multiple-input estimate ``S_xx^{-1} S_xy``.

    ``S_xx`` is scaled to unit diagonal before it is inverted (the drives' coherence matrix: well
    conditioned unless two drives are coherent); a drive silent in a bin (power below ``_TINY``)
    drops out of that bin, as under a pseudo-inverse.

    Parameters
    ----------
    avg : (..., G*G + M + G*M, F)
        Averaged transfer moments of ``G = drives`` drives (module doc).
    inverse : {"lapack", "adjugate"}
        ``numpy.linalg.inv`` (default; the bits of every stored result) or, for ``G <= 3``,
        :func:`first_row_of_inverse` (opt-in: cheaper per call, equal to rounding only; LAPACK for
        more drives).
    """
    _check_inverse(inverse)
    sxx, _, sxy = _split(avg, n_mics, drives)
    lead, f = avg.shape[:-2], avg.shape[-1]
    k = len(lead)
    # (..., F, G, G): [a, b] = S_{x_a x_b} (a view, as np.moveaxis gives it)
    a = sxx.reshape(*lead, drives, drives, f).transpose(*range(k), k + 2, k, k + 1)
    power = np.diagonal(a, axis1=-2, axis2=-1).real                    # (..., F, G)
    on = power > _TINY
    if on.all():  # the same values as the general branch (np.where picks every first value; + 0.0 kept)
        d = 1.0 / np.sqrt(power)
        scaled = d[..., :, None] * a * d[..., None, :]
        scaled += 0.0
    else:
        d = np.where(on, 1.0 / np.sqrt(np.where(on, power, 1.0)), 0.0)
        scaled = d[..., :, None] * a * d[..., None, :]
        scaled = scaled + np.eye(drives) * (~on)[..., None, :]        # a silent drive: identity row
    if inverse == "adjugate" and drives <= 3:
        first = first_row_of_inverse(scaled)
    else:
        first = np.linalg.inv(scaled)[..., 0, :]
    row = d[..., :1] * first * d                                       # (..., F, G): row 0 of S_xx^{-1}
    b = sxy.reshape(*lead, drives, n_mics, f)                          # (..., G, M, F)
    return np.einsum("...fa,...amf->...mf", row, b)


def level_from_moments(kind: str, avg: np.ndarray, n_mics: int, drives: int = 1, *,
                       inverse: str = "lapack") -> np.ndarray:
    """The level that a kind compares with the background's, ``(..., M, n_freqs)`` float64:
    the power ``S_yy`` for the power kinds, ``|H1|^2 = |S_xy|^2 / S_xx^2`` for the others (with
    ``drives > 1``: ``|H|^2`` of the own drive's multiple-input estimate, :func:`own_transfer`
    with ``inverse``)."""
    if not needs_reference(kind):
        return np.asarray(avg, dtype=np.float64)
    if drives > 1:
        h = own_transfer(avg, n_mics, drives, inverse=inverse)
        return h.real**2 + h.imag**2
    sxx, _, sxy = _split(avg, n_mics)
    mag2 = sxy.real**2 + sxy.imag**2
    return np.where(sxx > _TINY, mag2 / np.maximum(sxx, _TINY) ** 2, 0.0)


def power_from_moments(kind: str, avg: np.ndarray, n_mics: int, drives: int = 1) -> np.ndarray:
    """The microphones' time-averaged power ``S_yy``, ``(..., M, n_freqs)`` float64, of any kind."""
    if not needs_reference(kind):
        return np.asarray(avg, dtype=np.float64)
    return _split(avg, n_mics, drives)[1].copy()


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
                          db: bool = True, drives: int = 1, inverse: str = "lapack") -> np.ndarray:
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
    drives : int
        Drives in the moments (``1 + other_drives``; more than 1 for ``kind="transfer"`` only).
    inverse : {"lapack", "adjugate"}
        How :func:`own_transfer` inverts the drives' matrices (``drives > 1``; default the bits of
        every stored result, ``"adjugate"`` opt-in, equal to rounding).

    Returns
    -------
    features : (..., dim) float64
    """
    n_mics = background_ref.shape[0]
    if np.shape(avg)[-2] != n_rows(kind, n_mics, drives):
        raise ValueError(f"moments: expected shape (..., {n_rows(kind, n_mics, drives)}, {background_ref.shape[1]}) "
                         f"for kind={kind!r}, got {np.shape(avg)}")
    _check_inverse(inverse)
    level = level_from_moments(kind, avg, n_mics, drives, inverse=inverse)
    if level.shape[-2:] != background_ref.shape:
        raise ValueError(f"moments: expected shape (..., {n_rows(kind, n_mics, drives)}, {background_ref.shape[1]}) "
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
