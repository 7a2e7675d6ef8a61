"""Residuals of a twin against a stand-in's recording, as the calibration target words them (evaluation only).

A stand-in's recording stores what a real one cannot: the true deformed mesh of every sample
(``samples/mesh_vertices``). Against it the twin's *shape* at equal servo state is measured
directly, without the camera's noise floor (the marker and cloud residuals of
:func:`poe.calibrate.mechanics.per_sample_errors` never fall below that floor):

- **shape residual**: the twin's replayed surface (:func:`poe.calibrate.replay.replay`, the same
  rest-mesh vertex order as the stored mesh) against the stored true mesh of the same sample,
  vertex to vertex (:func:`vertex_distances`);
- **feature residual**: the recorded time-averaged power (n, m, f) dB against the twin's expected
  power at its own replayed shapes (:func:`twin_features`: the acoustic stage's
  :func:`poe.calibrate.acoustics.twin_spectra` and :func:`~poe.calibrate.acoustics.with_noise`,
  plus the twin's own device response), split by :func:`feature_split` into the *systematic* part
  (the mean over samples of recorded - twin, per mic and bin: gains, ripple, speaker, shape bias;
  what calibration can remove) and the *random* part (the per-sample deviation around that mean:
  nuisance noise, excitation draws, temperature drift; no twin parameter removes it per clip).

Cuts ``1 - after / before`` (:func:`raw_cut`) come with a percentile interval from a bootstrap over
trajectories (:func:`cluster_cut_interval`, clusters by :func:`poe.eval.bootstrap.unit_resamples`).
Nothing here is used by the calibration itself: it reads the truth.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Callable

import numpy as np

from ..eval.bootstrap import nan_interval, unit_resamples
from ..sim.acoustics import AcousticModel
from ..sim.config import SimConfig
from .acoustics import band_frequencies, signal_bins, twin_spectra, with_noise

logger = logging.getLogger(__name__)

__all__ = ["vertex_distances", "shape_summary", "feature_split", "raw_cut", "cluster_cut_interval",
           "device_response_db", "reseeded", "twin_features", "twin_residuals", "target_residuals"]


def vertex_distances(surface, truth, vertex_ids=None) -> dict[str, np.ndarray]:
    """Per-sample vertex-to-vertex distances of ``surface`` against ``truth``, both (n, v, 3) mm.

    ``vertex_ids`` (k,) int: only those vertices (e.g. the outer surface, ``finger.outer_ids``);
    None: all. Returns ``mean`` (n,) the mean Euclidean distance per sample and ``rms`` (n,) its
    root mean square per sample (mm).
    """
    S, T = np.asarray(surface, np.float64), np.asarray(truth, np.float64)
    if S.ndim != 3 or S.shape[2] != 3 or S.shape != T.shape:
        raise ValueError(f"surface, truth: expected the same shape (n, v, 3), got {S.shape} and {T.shape}")
    if vertex_ids is not None:
        ids = np.asarray(vertex_ids, np.int64)
        S, T = S[:, ids], T[:, ids]
    d = np.linalg.norm(S - T, axis=2)                       # (n, v)
    return {"mean": d.mean(axis=1), "rms": np.sqrt(np.mean(d**2, axis=1))}


def shape_summary(dist: dict[str, np.ndarray]) -> dict[str, float]:
    """Over samples: ``mean_mm`` (mean of the per-sample means) and ``rms_mm`` (RMS over all vertices
    and samples: the root of the mean per-sample mean square) of :func:`vertex_distances`' output."""
    return {"mean_mm": float(np.mean(dist["mean"])), "rms_mm": float(np.sqrt(np.mean(dist["rms"] ** 2)))}


def feature_split(d, bins=None, groups=None) -> dict:
    """Split feature residuals ``d`` (n, m, f) (recorded - twin, dB) into systematic and random parts.

    Over the (mic, bin) cells selected by ``bins`` (m, f) bool (None: all):

    - ``systematic_db``: RMS over cells of the mean over samples, ``sqrt(mean_c mean_i(d)^2)``;
    - ``random_db``: RMS over cells and samples of ``d - mean_i(d)`` (population sd, so that
      ``total_db^2 = systematic_db^2 + random_db^2`` exactly);
    - ``total_db``: RMS of ``d`` itself;
    - ``systematic_per_mic`` / ``random_per_mic`` (m,) the same per microphone; ``mean`` (m, f)
      the per-cell mean (NaN outside ``bins``); ``n_samples``, ``n_cells``.

    The mean of n samples keeps some noise: the systematic part of pure noise is not zero but about
    ``noise_in_systematic_db``, the RMS over cells of the mean's standard error (i.i.d. samples:
    ``random_db / sqrt(n)``; with ``groups`` (n,) the cluster of each sample, e.g. its trajectory,
    the cluster-robust one ``G / (G - 1) sum_g (sum_{i in g} dev_i)^2 / n^2``, since a trajectory's
    clips share a temperature drift). ``systematic_debiased_db``: ``sqrt(max(0, systematic^2 -
    noise_in_systematic^2))``, the systematic part with that noise taken out.
    """
    d = np.asarray(d, np.float64)
    if d.ndim != 3 or d.shape[0] < 1:
        raise ValueError(f"d: expected shape (n, m, f) with n >= 1, got {d.shape}")
    m, f = d.shape[1:]
    cells = np.ones((m, f), bool) if bins is None else np.asarray(bins, bool)
    if cells.shape != (m, f):
        raise ValueError(f"bins: expected shape ({m}, {f}), got {cells.shape}")
    if not cells.any():
        raise ValueError("bins: expected at least one selected (mic, bin) cell, got none")
    mean = d.mean(axis=0)
    dev = d - mean[None]
    sys_pm = np.array([np.sqrt(np.mean(mean[k, cells[k]] ** 2)) if cells[k].any() else np.nan for k in range(m)])
    rnd_pm = np.array([np.sqrt(np.mean(dev[:, k, cells[k]] ** 2)) if cells[k].any() else np.nan for k in range(m)])
    systematic = float(np.sqrt(np.mean(mean[cells] ** 2)))
    random = float(np.sqrt(np.mean(dev[:, cells] ** 2)))
    noise = random / np.sqrt(len(d)) if groups is None else float(np.sqrt(np.mean(_mean_variance(dev, groups)[cells])))
    return {"systematic_db": systematic, "random_db": random, "total_db": float(np.sqrt(np.mean(d[:, cells] ** 2))),
            "noise_in_systematic_db": float(noise),
            "systematic_debiased_db": float(np.sqrt(max(systematic**2 - noise**2, 0.0))), "systematic_per_mic": sys_pm,
            "random_per_mic": rnd_pm, "mean": np.where(cells, mean, np.nan), "n_samples": int(len(d)),
            "n_cells": int(cells.sum())}


def _mean_variance(dev: np.ndarray, groups) -> np.ndarray:
    """Cluster-robust variance (m, f) of the sample mean from deviations ``dev`` (n, m, f), ``groups`` (n,)."""
    g = np.asarray(groups)
    if g.shape != (len(dev),):
        raise ValueError(f"groups: expected shape ({len(dev)},), got {g.shape}")
    _, inv = np.unique(g, return_inverse=True)
    G = int(inv.max()) + 1
    sums = np.zeros((G,) + dev.shape[1:])
    np.add.at(sums, inv.ravel(), dev)
    return G / max(G - 1, 1) * np.sum(sums**2, axis=0) / len(dev) ** 2


def raw_cut(before: float, after: float) -> float:
    """The share of a residual removed, ``1 - after / before`` (``before`` > 0; negative: it grew)."""
    if not np.isfinite(before) or before <= 0:
        raise ValueError(f"before: expected a residual > 0, got {before}")
    return 1.0 - float(after) / float(before)


def cluster_cut_interval(before, after, statistic: Callable[[np.ndarray], float], groups, *,
                         n_resamples: int = 1000, seed: int = 0, confidence: float = 0.95) -> dict:
    """The raw cut of ``statistic`` and its percentile interval from a paired bootstrap over clusters.

    ``before``, ``after``: per-sample arrays (n, ...) of the two twins on the same n samples (same
    order); ``statistic(x[idx], g) -> float`` a residual of a subset, ``g`` its samples' cluster
    labels (a cluster drawn twice gets two labels; e.g. ``lambda d, g: feature_split(d, bins,
    g)["systematic_db"]``); ``groups`` (n,) the cluster (trajectory) of each sample. Each resample
    draws the clusters with replacement (:func:`poe.eval.bootstrap.unit_resamples`) and takes both
    twins on the same samples. Returns ``cut``, ``ci95`` [low, high], ``before``,
    ``after`` (the full-data statistic), ``n_clusters``, ``n_resamples``.
    """
    b, a = np.asarray(before), np.asarray(after)
    g = np.asarray(groups)
    if len(b) != len(a) or len(b) != len(g) or len(b) == 0:
        raise ValueError(f"before, after, groups: expected the same length n >= 1, got {len(b)}, {len(a)}, {len(g)}")
    sb, sa = float(statistic(b, g)), float(statistic(a, g))
    draws = []
    for idx in unit_resamples(g, n_resamples, seed=seed):
        # unit_resamples lists each drawn cluster's samples in increasing order: a new draw starts
        # where the label changes or the index does not increase
        labels = np.cumsum(np.r_[True, (g[idx][1:] != g[idx][:-1]) | (idx[1:] <= idx[:-1])])
        vb = float(statistic(b[idx], labels))
        draws.append(1.0 - float(statistic(a[idx], labels)) / vb if vb > 0 else np.nan)
    return {"cut": raw_cut(sb, sa), "ci95": nan_interval(draws, confidence), "before": sb, "after": sa,
            "n_clusters": int(len(np.unique(g))), "n_resamples": int(n_resamples)}


def device_response_db(cfg: SimConfig, finger, freqs) -> np.ndarray:
    """The twin's device response (m, f) dB at ``freqs`` (f,) Hz: per-mic gain + ripple + speaker curve,
    as :meth:`poe.sim.acoustics.AcousticModel.device_gain` applies it (drawn from the seed unless stated)."""
    model = AcousticModel(finger, cfg.acoustics, seed=cfg.seed)
    return 20.0 * np.log10(model.device_gain(np.asarray(freqs, np.float64)))


def reseeded(cfg: SimConfig, finger, seed: int) -> SimConfig:
    """``cfg`` with its device constants stated (the per-mic gain / ripple its seed draws) and ``seed``.

    The same twin (mechanics, acoustics, device) with other excitation and noise draws: a stand-in's
    true config shares its recording's seed, so its features share the recording's draws, which a
    twin that does not know them cannot (the random part's floor for such a twin).
    """
    model = AcousticModel(finger, cfg.acoustics, seed=cfg.seed)
    m = len(model.gain_db)
    ac = dataclasses.replace(cfg.acoustics, mic_gain_db=tuple(float(v) for v in model.gain_db),
                             mic_ripple_db=tuple(tuple(float(v) for v in row) for row in model._ripple.reshape(m, 6)))
    return dataclasses.replace(cfg, acoustics=ac, seed=int(seed))


def twin_features(cfg: SimConfig, finger, surfaces, trajectory, tensions, n_clip: int, fmin: float,
                  fmax: float, noise: bool = True) -> dict[str, np.ndarray]:
    """The twin's expected features at ``surfaces`` (n, v, 3): time-averaged power (n, m, f) dB.

    The acoustic stage's device-free render (:func:`poe.calibrate.acoustics.twin_spectra`, the
    excitation from ``cfg``'s trajectory streams; ``tensions`` (n, t) N set the servo whine) plus
    the twin's device response (:func:`device_response_db`), and with ``noise`` its noise power
    added (:func:`~poe.calibrate.acoustics.with_noise`: the noise does not pass through the device,
    as in :meth:`~poe.sim.acoustics.AcousticModel.record`). Returns ``features`` (n, m, f), ``clean``
    (n, m, f) (with device, no noise) and ``signal_bins`` (m, f) bool (the acoustic stage's
    :func:`~poe.calibrate.acoustics.signal_bins` of the expected powers).
    """
    args = (finger, surfaces, np.asarray(trajectory), np.asarray(tensions), int(n_clip), fmin, fmax)
    freqs = band_frequencies(cfg.acoustics.sr, fmin, fmax)
    clean = twin_spectra(cfg, *args) + device_response_db(cfg, finger, freqs)[None]
    if not noise:
        return {"features": clean, "clean": clean, "signal_bins": np.ones(clean.shape[1:], bool)}
    floor = twin_spectra(cfg, *args, noisy=True, speaker=False)
    feats = with_noise(clean, floor)
    return {"features": feats, "clean": clean, "signal_bins": signal_bins(clean, feats)}


def twin_residuals(cfg: SimConfig, ds, obs, mask, *, fmin: float = 200.0, fmax: float = 7000.0,
                   tolerance: float = 1.0, droop_iterations: int = 0, workers: int = 1,
                   replayed: dict | None = None) -> dict:
    """Replay ``cfg`` on recording ``ds``'s servo sequence and measure its residuals on ``mask``.

    ``obs``: the recording's :class:`poe.calibrate.mechanics.Observations` (its ``readings`` and
    ``runs``, :func:`poe.calibrate.run.observations`); ``mask`` (N,) bool the compared samples
    (contact-free inliers). ``ds`` must store the true meshes (a simulated stand-in). Returns, for
    the k = ``mask.sum()`` samples in file order: ``shape_outer`` / ``shape_all`` (the
    :func:`vertex_distances` of the outer-surface / all vertices), ``d`` (k, m, f) recorded - twin
    features dB (:func:`twin_features` at the replayed shapes and tensions), ``signal_bins`` (m, f),
    ``trajectory`` (k,) and ``converged`` (k,) of the replay. ``replayed``: a replay of ``cfg``
    already made (:func:`poe.calibrate.replay.replay`'s dict for all N samples), not repeated.
    """
    from .acoustics import recorded_spectra
    from .replay import replay, replay_config

    idx = np.flatnonzero(np.asarray(mask, bool))
    rep = replayed if replayed is not None else replay(replay_config(cfg, tolerance), obs.readings, obs.runs,
                                                       workers=workers, droop_iterations=droop_iterations)
    surf = rep["surface"][idx]
    truth = np.stack([ds.mesh_vertices(int(i)) for i in idx])
    traj = np.asarray(ds.trajectory)[idx]
    feats = twin_features(cfg, ds.finger, surf, traj, rep["tensions"][idx], ds.n_clip, fmin, fmax)
    d = recorded_spectra(ds, idx, fmin, fmax) - feats["features"]
    return {"shape_outer": vertex_distances(surf, truth, ds.finger.outer_ids), "shape_all": vertex_distances(surf, truth),
            "d": d, "signal_bins": feats["signal_bins"], "trajectory": traj, "converged": rep["converged"][idx]}


def target_residuals(twins: dict[str, dict], bins, *, n_resamples: int = 1000, seed: int = 0) -> dict:
    """The target's residuals of :func:`twin_residuals` outputs ``twins`` (``before``, ``after``, ``floor``).

    ``bins`` (m, f) bool: the feature cells compared (e.g. the calibrated twin's signal bins; one
    mask for all three). Per twin: ``shape`` (outer surface; ``shape_all``: all vertices,
    :func:`shape_summary`) and ``features`` (:func:`feature_split` on ``bins`` and on every bin, the
    per-mic parts as lists, the (m, f) mean dropped); then the raw cuts before -> after with trajectory-bootstrap intervals
    (:func:`cluster_cut_interval`) of the shape's mean distance and RMS and of the systematic and
    random feature parts, and the removable share removed, ``(before - after) / (before - floor)``.
    """
    def split(d, cells, g):
        s = feature_split(d, cells, g)
        out = {k: v for k, v in s.items() if np.isscalar(v)}
        out.update({k: [float(v) for v in s[k]] for k in ("systematic_per_mic", "random_per_mic")})
        return out

    out: dict = {}
    for name, r in twins.items():
        out[name] = {"shape": shape_summary(r["shape_outer"]), "shape_all": shape_summary(r["shape_all"]),
                     "features": split(r["d"], bins, r["trajectory"]),
                     "features_all_bins": split(r["d"], None, r["trajectory"]),
                     "n_samples": int(len(r["d"])), "n_not_converged": int(np.sum(~r["converged"]))}
    groups = twins["before"]["trajectory"]
    def feat(key, cells):
        return lambda d, g: feature_split(d, cells, g)[key]

    stats = {   # name: (per-sample values of a twin, statistic of a subset of them and its clusters)
        "shape_mean_mm": (lambda r: r["shape_outer"]["mean"], lambda x, g: np.mean(x)),
        "shape_rms_mm": (lambda r: r["shape_outer"]["rms"], lambda x, g: np.sqrt(np.mean(x**2))),
        "features_systematic_db": (lambda r: r["d"], feat("systematic_db", bins)),
        "features_systematic_debiased_db": (lambda r: r["d"], feat("systematic_debiased_db", bins)),
        "features_random_db": (lambda r: r["d"], feat("random_db", bins)),
        "features_systematic_all_bins_db": (lambda r: r["d"], feat("systematic_db", None)),
    }
    out["cuts"] = {}
    for k, (get, fn) in stats.items():
        c = cluster_cut_interval(get(twins["before"]), get(twins["after"]), fn, groups, n_resamples=n_resamples,
                                 seed=seed)
        if "floor" in twins:
            c["floor"] = float(fn(get(twins["floor"]), groups))
            gap = c["before"] - c["floor"]
            c["removable_share_removed"] = float((c["before"] - c["after"]) / gap) if gap > 0 else None
        out["cuts"][k] = c
    return out
