"""Stage 2: acoustics at the simulated shapes, closed form in dB.

At the calibrated shapes the twin renders each compared sample's clip without device constants
(``nuisances=False``: no per-mic gain, ripple or noise). In dB, per microphone ``m`` and bin ``f``,
the recording's time-averaged power then differs from the twin's by the device::

    d[i, m, f] = P_rec[i, m, f] - P_twin[i, m, f] = g_m + B(f)^T c_m + e[i, m, f]

with ``B`` the twin's ripple basis (:meth:`poe.sim.acoustics.AcousticModel.ripple_basis`, 6
log-frequency cosines / sines). ``g`` and ``c`` are linear: ordinary least squares per microphone
over the samples and the band's bins, one ``lstsq`` each, no iterations. ``e`` collects what the
device model does not explain (noise, shape error, model error); its spread across samples is
reported per microphone.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np

from ..audio.spectrogram import average_spectrogram, fft_frequencies
from ..sim.acoustics import AcousticModel
from ..sim.config import SimConfig
from ..sim.streams import ACOUSTIC_STREAMS, trajectory_streams

logger = logging.getLogger(__name__)

__all__ = ["band_frequencies", "recorded_spectra", "twin_spectra", "signal_bins", "fit_device", "device_db",
           "DeviceModel", "with_noise"]

_FRONT = {"n_fft": 168, "hop_length": 84, "window": ("tukey", 0.25)}


def band_frequencies(sr: int, fmin: float, fmax: float) -> np.ndarray:
    """Centre frequencies (f,) Hz of the spectrogram bins in [fmin, fmax] (n_fft = 168)."""
    f = fft_frequencies(sr, _FRONT["n_fft"])
    return f[(f >= fmin) & (f <= fmax)]


def _db(audio, sr: int, fmin: float, fmax: float) -> np.ndarray:
    return average_spectrogram(audio, sr, db=True, fmin=fmin, fmax=fmax, **_FRONT)


def recorded_spectra(ds, indices, fmin: float, fmax: float) -> np.ndarray:
    """Time-averaged power (n, m, f) dB of the recorded clips ``indices`` of dataset ``ds``."""
    return np.stack([_db(ds.audio(int(i)), ds.sr, fmin, fmax) for i in indices])


def twin_spectra(cfg: SimConfig, finger, surfaces: np.ndarray, trajectory: np.ndarray, tensions: np.ndarray,
                 n_clip: int, fmin: float, fmax: float, noisy: bool = False, speaker: bool = True) -> np.ndarray:
    """The twin's clips' time-averaged power (n, m, f) dB at ``surfaces`` (n, v, 3).

    No device constants (gain 0 dB, no ripple). ``noisy=False``: no noise either
    (``record(nuisances=False)``); ``noisy=True``: the config's noise levels (self, room, servo whine
    from ``tensions`` (n, t) N), to tell which bins the signal dominates. The excitation is drawn from
    the config's trajectory streams (the recording's own drive is unknown; a chirp is the same).
    ``speaker=False`` (with ``noisy=True``): the noise alone (:func:`with_noise`).
    """
    ac = dataclasses.replace(cfg.acoustics, mic_gain_db=(0.0,) * finger.n_mics,
                             mic_ripple_db=((0.0,) * 6,) * finger.n_mics, speaker_response_db=None)
    acoustic = AcousticModel(finger, ac, seed=cfg.seed)
    out, current, rngs = [], None, None
    for V, tid, T in zip(surfaces, trajectory, tensions):
        if tid != current:
            current = tid
            s = trajectory_streams(cfg.seed, int(tid))
            rngs = {k: s[k] for k in ACOUSTIC_STREAMS}
        y = acoustic.record(np.asarray(V, np.float64), n_clip, rngs, nuisances=noisy, servo_load=float(np.sum(T)),
                            temperature=ac.temperature, speaker=speaker)
        out.append(_db(acoustic.to_dtype(y), ac.sr, fmin, fmax))
    return np.stack(out)


def with_noise(clean: np.ndarray, noise: np.ndarray | None) -> np.ndarray:
    """Expected power (dB) of signal plus independent noise: ``10 log10(10^(clean/10) + 10^(noise/10))``.

    ``clean``, ``noise`` (n, m, f) dB (``noise`` from ``twin_spectra(..., noisy=True, speaker=False)``);
    None: ``clean``. Independent sources add in power, so the model's mean matches a noisy recording's
    where the noise floor lifts a bin, which a clean model misses (it pulls nonlinear fits off).
    """
    if noise is None:
        return clean
    return 10.0 * np.log10(10.0 ** (clean / 10.0) + 10.0 ** (noise / 10.0))


def signal_bins(clean: np.ndarray, noisy: np.ndarray, max_excess_db: float = 0.5) -> np.ndarray:
    """(m, f) bool: bins where the twin's noise raises the median power by at most ``max_excess_db``
    (0.5 dB: signal at least ~9 dB above the noise), from ``clean`` / ``noisy`` spectra (n, m, f) dB."""
    return np.median(noisy - clean, axis=0) <= max_excess_db


def device_db(gain: np.ndarray, ripple: np.ndarray | None, freqs: np.ndarray) -> np.ndarray:
    """The device's dB (m, f): ``gain`` (m,) plus ``ripple`` (m, 6) @ basis(freqs) (None: no ripple)."""
    out = np.repeat(np.asarray(gain, float)[:, None], len(freqs), axis=1)
    if ripple is not None:
        out = out + np.asarray(ripple, float) @ AcousticModel.ripple_basis(freqs)
    return out


def fit_device(d: np.ndarray, freqs: np.ndarray, ripple: bool = True, bins: np.ndarray | None = None) -> dict:
    """Closed-form per-mic gain (m,) and ripple (m, 6) from dB differences ``d`` (n, m, f).

    Least squares of ``d[i, m, f] ~ g_m + B(f)^T c_m`` over all samples and the bins ``bins``
    (m, f) bool (default all); the same design for every sample, so the solution is that of the
    sample mean, one ``lstsq`` per microphone. Returns ``gain``, ``ripple`` (zeros when
    ``ripple=False``), ``rms_before`` / ``rms_after`` (m,) dB over those bins (before: no device),
    ``spread`` (m,) the across-sample sd of the residual (dB) and ``bins``.
    """
    d = np.asarray(d, float)
    if d.ndim != 3 or d.shape[2] != len(freqs):
        raise ValueError(f"d: expected shape (n, m, {len(freqs)}), got {d.shape}")
    m = d.shape[1]
    bins = np.ones((m, len(freqs)), bool) if bins is None else np.asarray(bins, bool)
    B = AcousticModel.ripple_basis(freqs)
    X = np.concatenate([np.ones((1, len(freqs))), B], axis=0).T if ripple else np.ones((len(freqs), 1))
    mean = d.mean(axis=0)                                     # (m, f)
    coef = np.zeros((m, X.shape[1]))
    for k in range(m):
        if bins[k].sum() < X.shape[1]:
            raise ValueError(f"mic{k + 1}: {int(bins[k].sum())} usable bins, fewer than the {X.shape[1]} unknowns")
        coef[k] = np.linalg.lstsq(X[bins[k]], mean[k, bins[k]], rcond=None)[0]
    gain = coef[:, 0]
    rip = coef[:, 1:] if ripple else np.zeros((m, 6))
    e = d - device_db(gain, rip, freqs)[None]

    def rms(x):
        return np.array([np.sqrt(np.mean(x[:, k, bins[k]] ** 2)) for k in range(m)])

    return {"gain": gain, "ripple": rip, "rms_before": rms(d), "rms_after": rms(e),
            "spread": np.array([e[:, k, bins[k]].std(axis=0).mean() for k in range(m)]), "bins": bins}


class DeviceModel:
    """The closed-form part of the acoustic fit: per-mic gain, ripple and a common speaker response.

    ``d[i, m, f] ~ g_m + B(f)^T c_m + B(f)^T s`` over the bins ``bins`` (m, f) bool, ``B`` the ripple
    basis (6, f) (no constant term, so the level stays the gains'). A speaker curve common to all
    mics is exactly the mean of the per-mic ripples: with both, the gauge ``sum_m c_m = 0`` fixes
    it (the speaker response is what the mics share, each ripple the mic's own deviation). Linear
    in ``d``: :meth:`coefficients` is one matrix product (the pseudo-inverse of the design on the
    sample mean), :meth:`residual` the projection that the nonlinear fit's residual uses.
    """

    def __init__(self, freqs: np.ndarray, bins: np.ndarray, ripple: bool = True, speaker: bool = False):
        bins = np.asarray(bins, bool)
        m, nf = bins.shape
        if nf != len(freqs):
            raise ValueError(f"bins: expected shape (m, {len(freqs)}), got {bins.shape}")
        B = AcousticModel.ripple_basis(freqs).T                              # (f, 6)
        self.m, self.ripple, self.speaker, self.bins = m, bool(ripple), bool(speaker), bins
        n_full = m + 6 * m * self.ripple + 6 * self.speaker
        G = np.zeros((m, nf, n_full))
        for k in range(m):
            G[k, :, k] = 1.0
            if self.ripple:
                G[k, :, m + 6 * k:m + 6 * k + 6] = B
        if self.speaker:
            G[:, :, n_full - 6:] = B[None]
        T = np.eye(n_full)
        if self.ripple and self.speaker:          # gauge: the last mic's ripple = -sum of the others'
            last = slice(m + 6 * (m - 1), m + 6 * m)
            T[last, m:m + 6 * (m - 1)] = -np.tile(np.eye(6), (1, m - 1))
            T = np.delete(T, np.arange(last.start, last.stop), axis=1)
        self.G, self.T = G, T
        X = np.concatenate([G[k][bins[k]] @ T for k in range(m)])
        per_mic = 1 + 6 * self.ripple
        for k in range(m):
            if bins[k].sum() < per_mic:
                raise ValueError(f"mic{k + 1}: {int(bins[k].sum())} usable bins, fewer than the {per_mic} unknowns")
        if np.linalg.matrix_rank(X) < X.shape[1]:
            raise ValueError(f"device model: the design has rank {np.linalg.matrix_rank(X)} < {X.shape[1]} unknowns")
        self.X = X
        self._pinv = np.linalg.pinv(X)

    def coefficients(self, d: np.ndarray) -> np.ndarray:
        """All coefficients (gain m, ripple 6m if fitted, speaker 6 if fitted) from ``d`` (n, m, f) dB."""
        mean = np.asarray(d, float).mean(axis=0)
        y = np.concatenate([mean[k, self.bins[k]] for k in range(self.m)])
        return self.T @ (self._pinv @ y)

    def device(self, coef: np.ndarray) -> np.ndarray:
        """The device's dB (m, f) of coefficients ``coef``."""
        return np.einsum("kfc,c->kf", self.G, coef)

    def residual(self, d: np.ndarray) -> np.ndarray:
        """``d`` (n, m, f) minus its closed-form device fit (linear in ``d``)."""
        return np.asarray(d, float) - self.device(self.coefficients(d))[None]

    def unpack(self, coef: np.ndarray) -> dict:
        """``gain`` (m,), ``ripple`` (m, 6) (zeros if not fitted), ``speaker`` (6,) or None."""
        m = self.m
        rip = coef[m:m + 6 * m].reshape(m, 6) if self.ripple else np.zeros((m, 6))
        return {"gain": coef[:m], "ripple": rip, "speaker": coef[-6:] if self.speaker else None}

    def covariance(self, residual_variance: float, n_samples: int) -> np.ndarray:
        """Covariance of :meth:`coefficients` for i.i.d. per-(sample, bin) errors: ``s^2 T (n X^T X)^-1 T^T``."""
        cov = float(residual_variance) * np.linalg.inv(self.X.T @ self.X) / max(int(n_samples), 1)
        return self.T @ cov @ self.T.T
