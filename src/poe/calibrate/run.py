"""``calibrate``: fit the twin to a format-v1 recording, staged (mechanics, then acoustics).

1. Compared samples: contact-free (the file's ``contact`` flag), whole trajectories, at most
   ``max_samples``; the replay still steps every sample of those trajectories.
2. Mechanics (:mod:`poe.calibrate.mechanics`): FEM replays of the recording's servo sequence,
   bounded least squares against its markers and clouds; outliers flagged after the fit;
   identifiability (Jacobian rank, local Fisher) and 95 % intervals (``intervals``: by default the wider
   of the cluster-robust one over trajectories and the textbook one).
3. Acoustics at the calibrated shapes (:mod:`poe.calibrate.acoustic_fit`): per-mic gain, ripple and
   speaker response in closed form, mic heights, duct / wall loss, structure level and temperature
   by bounded least squares (no FEM).
4. The calibrated :class:`poe.sim.SimConfig` (YAML), ``results.json``, ``report.md``, figures
   (:mod:`poe.calibrate.report`).

Only the recording is read: its servo readings, markers, clouds, contact flags, audio and finger
geometry, never its ``config`` attribute (a stand-in's config stays unseen).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

import numpy as np

from ..config import load_config
from ..data import PoeDataset
from ..sim.config import SimConfig
from .acoustic_fit import acoustic_stage
from .config import CalibrateConfig
from .mechanics import (INTERVAL_METHODS, Observations, fit_mechanics, identifiability, parameter_intervals,
                        per_sample_errors)
from .parameters import PARAMETERS, apply_parameters, parameter_values, resolve_parameters
from .replay import replay, replay_config, trajectory_runs

logger = logging.getLogger(__name__)

__all__ = ["calibrate", "observations"]


def observations(ds: PoeDataset, max_samples: int | None = None) -> tuple[Observations, dict]:
    """The compared samples of ``ds`` and a summary of what was left out (counts, ids)."""
    contact = np.asarray(ds.contact, bool)
    runs = trajectory_runs(ds.trajectory)
    chosen, n_use = [], 0
    for idx in runs:
        if max_samples is not None and n_use >= max_samples:
            break
        chosen.append(idx)
        n_use += int((~contact[idx]).sum())
    n = len(ds)
    use = np.zeros(n, bool)
    for idx in chosen:
        use[idx] = ~contact[idx]
    if not use.any():
        raise ValueError(f"{ds.path}: no contact-free sample to calibrate against")
    chosen_all = np.concatenate(chosen)
    # a trajectory's samples after its last compared one cannot change a compared sample: not replayed
    # (the twin's contact episodes end its trajectories, so these are mostly contact samples)
    runs = [idx[: int(np.flatnonzero(use[idx])[-1]) + 1] for idx in chosen if use[idx].any()]
    replayed = np.concatenate(runs)
    clouds = [ds.cloud(int(i)).astype(np.float64) if use[i] else np.zeros((0, 3)) for i in range(n)]
    obs = Observations(readings=np.asarray(ds.servo_positions, float), runs=runs, use=use,
                       keypoints=np.where(ds.keypoint_visible[..., None], ds.keypoints, np.nan).astype(np.float64),
                       clouds=clouds, keypoint_ids=np.asarray(ds.finger.keypoint_ids),
                       outer_ids=np.asarray(ds.finger.outer_ids), trajectory=np.asarray(ds.trajectory))
    left = {"n_samples": n, "n_replayed": int(len(replayed)), "n_compared": int(use.sum()),
            "n_trajectories": len(runs), "contact_left_out": [int(i) for i in chosen_all if contact[i]],
            "not_replayed": int(n - len(replayed))}
    return obs, left


def _summary(obs: Observations, surface: np.ndarray, mask: np.ndarray) -> dict:
    e = per_sample_errors(obs, surface)
    m = e["marker"][mask]
    return {"marker_rms_mm": float(np.sqrt(np.nanmean(m**2))), "marker_mean_mm": float(np.nanmean(m)),
            "cloud_to_surface_mm": float(np.nanmean(e["cloud"][mask])), "per_sample_marker_rms":
            np.sqrt(np.nanmean(e["marker"] ** 2, axis=1)), "per_sample_cloud": e["cloud"]}


def _outliers(rms: np.ndarray, use: np.ndarray, k: float) -> np.ndarray:
    """Compared samples whose marker RMS exceeds median + k * 1.4826 MAD (robust z-score)."""
    x = rms[use]
    med = np.median(x)
    mad = 1.4826 * np.median(np.abs(x - med)) + 1e-12
    out = np.zeros_like(use)
    out[use] = x > med + k * mad
    return out


def _mechanics(cfg: CalibrateConfig, base: SimConfig, obs: Observations, progress: bool) -> dict:
    params = [p for p in resolve_parameters(cfg.parameters, cfg.bounds) if p.stage == "mechanics"]
    start = parameter_values(base, params)
    oc = cfg.optimiser
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=(oc.max_nfev + 1) * (len(params) + 1), unit="replay", desc="poe-calibrate mechanics (at most)")
    try:
        fit = fit_mechanics(base, params, start, obs, marker_sigma=oc.marker_sigma, cloud_sigma=oc.cloud_sigma,
                            max_nfev=oc.max_nfev, diff_step=oc.diff_step, loss=oc.loss, f_scale=oc.f_scale,
                            xtol=oc.xtol, ftol=oc.ftol, replay_tolerance=cfg.replay_tolerance,
                            droop_iterations=cfg.replay_droop_iterations,
                            workers=cfg.workers, backend=cfg.backend, progress=bar)
    finally:
        if bar is not None:
            bar.close()
    groups = np.repeat(obs.trajectory[obs.use], 22)     # 21 marker coordinates + 1 cloud row per sample
    ident = identifiability(fit)
    every = {m: parameter_intervals(fit, groups, method=m, n_boot=cfg.bootstrap, seed=cfg.seed)
             for m in INTERVAL_METHODS if m != "bootstrap" or cfg.bootstrap}
    return {"fit": fit, "identifiability": ident, "intervals": every.get(cfg.intervals), "interval_method": cfg.intervals,
            "intervals_by_method": every,
            "config": apply_parameters(base, params, fit.estimate)}


def _acoustics(cfg: CalibrateConfig, ds: PoeDataset, base: SimConfig, calibrated: SimConfig, surface: np.ndarray,
               tensions: np.ndarray, mask: np.ndarray) -> dict:
    """Stage 3 (:func:`poe.calibrate.acoustic_fit.acoustic_stage`); its ``config`` has the fitted values stated."""
    return acoustic_stage(cfg, ds, base, calibrated, surface, tensions, mask)


def _noise(config: CalibrateConfig, calibrated: SimConfig) -> dict:
    """Noise levels and feature SNR from ``config.repeatability`` (and the calibrated twin's own SNR)."""
    import tempfile

    from ..sim.repeatability import simulate_repeatability
    from .noise import feature_snr, fit_noise, protocol_groups

    with PoeDataset(config.repeatability) as rep:
        groups = protocol_groups(rep)
        snr = feature_snr(rep, groups["holding"])
        levels = fit_noise(rep, groups, calibrated)
        n_poses, n_clips = rep.attrs["protocol"]["n_poses"], rep.attrs["protocol"]["n_clips"]
    twin = dataclasses.replace(calibrated, acoustics=dataclasses.replace(calibrated.acoustics, nuisance_scale=1.0,
                                                                         **levels))
    with tempfile.TemporaryDirectory() as tmp:
        path = simulate_repeatability(twin, Path(tmp) / "twin_repeatability.h5", n_poses, n_clips)
        with PoeDataset(path) as ds:
            twin_snr = feature_snr(ds, protocol_groups(ds)["holding"])
    return {"levels": levels, "feature_snr": snr, "calibrated_twin_feature_snr": twin_snr}


def _cpu() -> float:
    """CPU seconds of this process and its finished children (the replay workers)."""
    import resource

    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def calibrate(config: CalibrateConfig, data, out_dir, *, progress: bool = True) -> dict:
    """Calibrate the twin of ``config.base`` to recording ``data``; writes into ``out_dir``.

    Returns the results dict (also ``out_dir/results.json``); the calibrated SimConfig is
    ``out_dir/<name>.yaml``.
    """
    from .report import write_outputs

    if not isinstance(config, CalibrateConfig):
        raise TypeError(f"config: expected a CalibrateConfig, got {type(config).__name__}")
    tic, cpu0 = time.perf_counter(), _cpu()
    base = load_config(SimConfig, config.base)
    with PoeDataset(data) as ds:
        base = dataclasses.replace(base, finger=ds.finger.config)
        obs, left = observations(ds, config.max_samples)
        names = [p.name for p in resolve_parameters(config.parameters, config.bounds)]
        mech = _mechanics(config, base, obs, progress) if any(PARAMETERS[n].stage == "mechanics" for n in names) \
            else None
        calibrated = mech["config"] if mech else base
        t_mech, cpu_mech = time.perf_counter() - tic, _cpu() - cpu0
        kw = {"workers": config.workers, "backend": config.backend, "droop_iterations": config.replay_droop_iterations}
        tol = config.replay_tolerance
        before = replay(replay_config(base, tol), obs.readings, obs.runs, **kw)["surface"]
        after = replay(replay_config(calibrated, tol), obs.readings, obs.runs, **kw)
        rms_after = _summary(obs, after["surface"], obs.use)["per_sample_marker_rms"]
        outliers = _outliers(rms_after, obs.use, config.outlier_sigma)
        inliers = obs.use & ~outliers
        summary = {"before": _summary(obs, before, inliers), "after": _summary(obs, after["surface"], inliers)}
        acoustic = None
        if config.acoustics.enabled:
            acoustic = _acoustics(config, ds, base, calibrated, after["surface"], after["tensions"], inliers)
            calibrated = acoustic.pop("config")
        noise = _noise(config, calibrated) if config.repeatability else None
        if noise is not None:
            scale = calibrated.acoustics.nuisance_scale or 1.0
            calibrated = dataclasses.replace(calibrated, acoustics=dataclasses.replace(
                calibrated.acoustics, **{k: noise["levels"][k] / scale for k in ("self_noise", "room_noise", "servo_noise")}))
        calibrated = dataclasses.replace(calibrated, name=config.name)
        left["outliers"] = [int(i) for i in np.flatnonzero(outliers)]
        timing = {"mechanics_s": t_mech, "total_s": time.perf_counter() - tic, "mechanics_cpu_s": cpu_mech,
                  "total_cpu_s": _cpu() - cpu0}
        return write_outputs(Path(out_dir), config, data, base, calibrated, mech, acoustic, summary, left, timing,
                             noise)
