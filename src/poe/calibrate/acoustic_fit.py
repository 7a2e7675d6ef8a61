"""Stage 3 in full: the acoustic parameters at the simulated shapes, no FEM.

Two kinds of parameters (:data:`poe.calibrate.parameters.PARAMETERS`, stage ``"acoustics"``):

- **linear in dB** (closed form, :class:`poe.calibrate.acoustics.DeviceModel`): per-mic gain and
  ripple, the speaker response (a curve common to every mic, gauge ``sum_m ripple_m = 0``);
- **nonlinear** (bounded least squares, ``scipy.optimize.least_squares``): the microphones' heights
  along the wall (``acoustics.mic_height_offset[k]``), the duct's wall loss (``duct_loss``), the
  wall coupling (``wall_loss``), the structure-borne level (``structure_level``) and the
  temperature (``temperature``: the speed of sound). Each residual evaluation re-renders the
  compared clips at the fixed simulated shapes (:func:`poe.calibrate.acoustics.twin_spectra`);
  the linear part is projected out in closed form at every evaluation (variable projection), so
  the optimiser only sees the nonlinear parameters and their Jacobian is the *marginal* one
  (the gains, ripple and speaker curve free), the identifiability analysis' input.

Identifiability: the same rule as the mechanics (:func:`poe.calibrate.mechanics.identifiability`):
rank of the projected Jacobian in [0, 1]-scaled coordinates, ``cov = s^2 (J^T J)^+``, identifiable
when the 95 % half-width is below 10 % of the bound range; here the half-width is the larger of
that Fisher one and a cluster-robust (per clip) sandwich one, since a clip's bins share errors.
The unprojected Jacobian gives the half-width with the device known (``halfwidth_known_device``): their ratio says how much a
parameter is confounded with the closed-form part.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
from scipy.optimize import least_squares

from ..sim.acoustics import AcousticModel
from ..sim.config import SimConfig
from .acoustics import (DeviceModel, band_frequencies, device_db, recorded_spectra, signal_bins, twin_spectra,
                        with_noise)
from .mechanics import bootstrap_steps
from .parameters import Parameter, resolve_parameters

logger = logging.getLogger(__name__)

__all__ = ["acoustic_values", "apply_acoustic", "fit_nonlinear", "bootstrap_intervals", "fit_acoustics_at",
           "acoustic_stage"]

_SPEAKER = "acoustics.speaker_response_db"


def _field(p: Parameter) -> tuple[str, int | None]:
    rest = p.path.partition(".")[2]
    if "[" in rest:
        return rest[:rest.index("[")], int(rest[rest.index("[") + 1:-1])
    return rest, None


def acoustic_values(cfg: SimConfig, params: list[Parameter]) -> np.ndarray:
    """Current values (p,) of the nonlinear acoustic ``params`` in ``cfg`` (unset mic offsets: 0 mm)."""
    out = []
    for p in params:
        name, k = _field(p)
        v = getattr(cfg.acoustics, name)
        out.append(0.0 if (k is not None and v is None) else float(v[k] if k is not None else v))
    return np.asarray(out)


def apply_acoustic(cfg: SimConfig, params: list[Parameter], values) -> SimConfig:
    """A copy of ``cfg`` with the nonlinear acoustic ``params`` set to ``values`` (p,)."""
    values = np.asarray(values, dtype=float)
    if values.shape != (len(params),):
        raise ValueError(f"values: expected shape ({len(params)},), got {values.shape}")
    changes: dict = {}
    offsets = list(cfg.acoustics.mic_height_offset or (0.0,) * cfg.finger.n_mics)
    for p, v in zip(params, values):
        if p.stage != "acoustics" or p.linear:
            raise ValueError(f"apply_acoustic: {p.name} is not a nonlinear acoustic parameter")
        name, k = _field(p)
        if k is not None:
            offsets[k] = float(v)
            changes[name] = tuple(offsets)
        else:
            changes[name] = float(v)
    return dataclasses.replace(cfg, acoustics=dataclasses.replace(cfg.acoustics, **changes))


def _identifiability(J: np.ndarray, r: np.ndarray, n_samples: int, rel_tol: float = 1e-3, share: float = 0.1) -> dict:
    """Fisher analysis of ``J`` (rows, p) at residual ``r`` (rows,), rows sample-major (``n_samples`` blocks).

    ``sd_scaled``: the i.i.d. Fisher sd, ``s^2 (J^T J)^+``; ``sd_sandwich``: the cluster-robust sd
    with one cluster per sample, ``(J^T J)^+ (sum_i J_i^T r_i r_i^T J_i) (J^T J)^+``, which allows
    errors shared by a clip's bins. The mechanics' rule decides ``identifiable`` on the larger of
    the two (not in the null space, 95 % half-width below ``share`` of the bound range).
    """
    n, p = J.shape
    _, s, Vt = np.linalg.svd(J, full_matrices=False)
    keep = s > rel_tol * max(s[0], 1e-300)
    null = Vt[~keep]
    in_null = np.sum(null**2, axis=0) if len(null) else np.zeros(p)
    s2 = float(r @ r) / max(n - p, 1)
    inv = np.linalg.pinv(J.T @ J)
    sd = np.sqrt(np.maximum(np.diag(s2 * inv), 0.0))
    g = np.einsum("ikp,ik->ip", J.reshape(n_samples, -1, p), r.reshape(n_samples, -1))    # per-sample scores
    sand = np.sqrt(np.maximum(np.diag(inv @ (g.T @ g) @ inv), 0.0))
    return {"singular_values": s.tolist(), "rank": int(keep.sum()), "n_parameters": p, "sd_scaled": sd.tolist(),
            "sd_sandwich_scaled": sand.tolist(), "null_weight": in_null.tolist(),
            "identifiable": ((in_null < 0.5) & (1.96 * np.maximum(sd, sand) < share)).tolist(), "residual_variance": s2}


def fit_nonlinear(cfg: SimConfig, params: list[Parameter], rec: np.ndarray, render, dev: DeviceModel, *,
                  max_nfev: int = 30, diff_step: float = 0.02, loss: str = "linear", f_scale: float = 3.0,
                  xtol: float = 1e-3, ftol: float = 1e-4) -> dict:
    """Bounded least squares of the nonlinear acoustic ``params`` against ``rec`` (n, m, f) dB.

    ``render(cfg) -> (n, m, f)`` dB is the twin's spectra at the fixed shapes; the residual is
    ``dev.residual(rec - render(cfg))`` on ``dev.bins`` (the closed-form part projected out). In
    [0, 1]-scaled coordinates over the bounds, from the values in ``cfg``. Returns ``estimate``
    (p,), ``start``, ``u`` (scaled), ``n_renders``, ``cost_start`` / ``cost``, ``message``, the
    projected and unprojected Jacobians' identifiability (``identifiability``,
    ``identifiability_known_device``).
    """
    lo = np.array([p.bounds[0] for p in params])
    span = np.array([p.span for p in params])
    start = acoustic_values(cfg, params)
    u0 = np.clip((start - lo) / span, 0.0, 1.0)
    count = [0]

    def raw(u):
        count[0] += 1
        return rec - render(apply_acoustic(cfg, params, lo + np.asarray(u) * span))

    def resid(u):
        return dev.residual(raw(u))[:, dev.bins].ravel()

    r0 = resid(u0)
    res = least_squares(resid, u0, bounds=(0.0, 1.0), diff_step=diff_step, loss=loss, f_scale=f_scale,
                        max_nfev=max_nfev, xtol=xtol, ftol=ftol, method="trf")
    d_hat = raw(res.x)
    J_raw = np.empty((int(dev.bins.sum()) * rec.shape[0], len(params)))
    J_proj = np.empty_like(J_raw)
    for j in range(len(params)):                     # forward differences inward from the bounds
        h = diff_step if res.x[j] + diff_step <= 1.0 else -diff_step
        u = res.x.copy()
        u[j] += h
        dd = (raw(u) - d_hat) / h
        J_raw[:, j] = dd[:, dev.bins].ravel()
        J_proj[:, j] = dev.residual(dd)[:, dev.bins].ravel()
    e = dev.residual(d_hat)[:, dev.bins].ravel()
    ident = _identifiability(J_proj, e, rec.shape[0])
    known = _identifiability(J_raw, e, rec.shape[0])     # the same residual, the device held at its fit
    logger.info("acoustic fit: %d renders, cost %.4g -> %.4g (%s)", count[0], 0.5 * float(r0.ravel() @ r0.ravel()),
                res.cost, res.message)
    return {"params": params, "estimate": lo + res.x * span, "start": start, "u": res.x, "n_renders": count[0],
            "cost_start": 0.5 * float(r0.ravel() @ r0.ravel()), "cost": float(res.cost), "message": str(res.message),
            "identifiability": ident, "identifiability_known_device": known, "d": d_hat, "jacobian": J_proj,
            "jacobian_raw": J_raw, "residual": e}


def bootstrap_intervals(nl: dict, groups: np.ndarray, n_boot: int = 200, seed: int = 0) -> np.ndarray:
    """95 % intervals (p, 2) of the nonlinear estimates from a bootstrap over ``groups`` (rows,).

    The mechanics' draws (:func:`poe.calibrate.mechanics.bootstrap_steps`): resample the groups
    (trajectories) with replacement, one weighted Gauss-Newton step ``-(J^T W J)^+ J^T W r`` from the
    full-data optimum on the projected Jacobian, clipped to the bounds; the 2.5 / 97.5 % quantiles.
    """
    draws = np.clip(bootstrap_steps(nl["u"], nl["jacobian"], nl["residual"], groups, n_boot, seed), 0.0, 1.0)
    lo = np.array([p.bounds[0] for p in nl["params"]])
    span = np.array([p.span for p in nl["params"]])
    q = np.quantile(draws, [0.025, 0.975], axis=0).T
    return lo[:, None] + q * span[:, None]


def _rms(x: np.ndarray, bins: np.ndarray) -> np.ndarray:
    return np.array([np.sqrt(np.mean(x[:, k, bins[k]] ** 2)) for k in range(len(bins))])


def _linear_rows(dev: DeviceModel, coef: np.ndarray, e: np.ndarray, n: int, speaker_param: Parameter | None) -> dict:
    """Fisher sds of the closed-form coefficients (i.i.d. residual errors) and the speaker rows."""
    s2 = float(np.sum(e[:, dev.bins] ** 2)) / max(e.shape[0] * int(dev.bins.sum()) - dev.X.shape[1], 1)
    sd = np.sqrt(np.maximum(np.diag(dev.covariance(s2, n)), 0.0))
    out = {"gain_fisher_sd": sd[:dev.m], "residual_variance": s2}
    if dev.ripple:
        out["ripple_fisher_sd"] = sd[dev.m:dev.m + 6 * dev.m].reshape(dev.m, 6)
    if speaker_param is not None:
        out["speaker_fisher_sd"] = sd[-6:]
        out["speaker_identifiable"] = (1.96 * sd[-6:] < 0.1 * speaker_param.span).tolist()
    return out


def _joint_linear_sd(J_raw: np.ndarray, dev: DeviceModel, r: np.ndarray, n: int, speaker_param: Parameter) -> dict:
    """Gain and speaker sds *marginal* over the nonlinear parameters: the joint Jacobian ``[J_raw, X]``.

    The closed-form sds (:func:`_linear_rows`) hold the nonlinear estimates fixed; a speaker curve
    confounded with, e.g., the wall loss is only identifiable jointly. The larger of the Fisher and
    the per-clip sandwich sd decides ``speaker_identifiable`` (95 % half-width < 10 % of the range).
    """
    A = np.hstack([J_raw, np.tile(dev.X, (n, 1))])     # rows sample-major, each clip's bins in dev.X's order
    ident = _identifiability(A, r, n)
    sd = np.maximum(ident["sd_scaled"], ident["sd_sandwich_scaled"])[J_raw.shape[1]:]
    return {"gain_sd_joint": sd[:dev.m], "speaker_sd_joint": sd[-6:],
            "speaker_identifiable": (1.96 * sd[-6:] < 0.1 * speaker_param.span).tolist()}


def fit_acoustics_at(fit_cfg, calibrated: SimConfig, params: list[Parameter], rec: np.ndarray, args: tuple,
                     freqs: np.ndarray, prior: AcousticModel | None = None, n_boot: int = 0, seed: int = 0) -> dict:
    """The acoustic fit at fixed shapes: ``params`` (acoustic stage) against ``rec`` (n, m, f) dB.

    ``fit_cfg``: :class:`poe.calibrate.config.AcousticFitConfig`; ``args``: ``(finger, surfaces (n, v, 3),
    trajectory (n,), tensions (n, t), n_clip, fmin, fmax)`` of :func:`twin_spectra`; ``prior``: the
    base twin's acoustic model (its drawn device constants give ``rms_base``); ``n_boot`` > 0: bootstrap
    intervals over trajectories of the nonlinear estimates (``nonlinear["interval95"]``). Returns the closed-form
    results (``gain``, ``ripple``, ``speaker``, RMS residuals per mic: ``rms_before`` no device,
    ``rms_linear_only`` the closed form at the start values, ``rms_after``), ``nonlinear`` (the fit of
    :func:`fit_nonlinear`, or None; its ``written`` values are the estimates, except that a parameter
    not identifiable stays at its start value with ``fit_cfg.unidentified = "base"``, listed in
    ``kept_at_base``) and ``config``: ``calibrated`` with those values stated.
    """
    nonlin = [p for p in params if not p.linear]
    speaker = next((p for p in params if p.name == _SPEAKER), None)
    noise = twin_spectra(calibrated, *args, noisy=True, speaker=False) if fit_cfg.noise_in_model else None
    clean0 = twin_spectra(calibrated, *args)
    bins = signal_bins(clean0, twin_spectra(calibrated, *args, noisy=True), fit_cfg.max_noise_excess_db)
    sim0 = with_noise(clean0, noise)
    dev = DeviceModel(freqs, bins, ripple=fit_cfg.ripple, speaker=speaker is not None)
    d0 = rec - sim0
    out = {"freqs": freqs, "bins": bins, "n_bins": bins.sum(axis=1), "rms_linear_only": _rms(dev.residual(d0), bins),
           "nonlinear": None}
    cfg = calibrated
    d = d0
    if nonlin:
        sub = _subset(len(rec), fit_cfg.nonlinear_samples)
        sub_args = (args[0], args[1][sub], args[2][sub], args[3][sub], *args[4:])
        dev_sub = dev if len(sub) == len(rec) else DeviceModel(freqs, bins, ripple=fit_cfg.ripple,
                                                                speaker=speaker is not None)
        noise_sub = None if noise is None else noise[sub]
        nl = fit_nonlinear(calibrated, nonlin, rec[sub], lambda c: with_noise(twin_spectra(c, *sub_args), noise_sub),
                           dev_sub,
                           max_nfev=fit_cfg.max_nfev, diff_step=fit_cfg.diff_step, loss=fit_cfg.loss,
                           f_scale=fit_cfg.f_scale, xtol=fit_cfg.xtol, ftol=fit_cfg.ftol)
        nl.pop("d")
        nl["n_samples"] = len(sub)
        if n_boot:
            groups = np.repeat(np.asarray(args[2])[sub], int(bins.sum()))
            nl["interval95"] = bootstrap_intervals(nl, groups, n_boot, seed)
        if speaker is not None:
            out.update(_joint_linear_sd(nl["jacobian_raw"], dev_sub, nl["residual"], len(sub), speaker))
        for key in ("jacobian", "jacobian_raw", "residual"):
            nl.pop(key)
        ok = np.asarray(nl["identifiability"]["identifiable"], bool) | (fit_cfg.unidentified == "estimate")
        nl["written"] = np.where(ok, nl["estimate"], nl["start"])     # what the calibrated config states
        nl["kept_at_base"] = [p.name for p, k in zip(nonlin, ok) if not k]
        if nl["kept_at_base"]:
            logger.warning("acoustic fit: %s not identifiable on these samples: kept at the base value",
                           ", ".join(nl["kept_at_base"]))
        cfg = apply_acoustic(calibrated, nonlin, nl["written"])
        d = rec - with_noise(twin_spectra(cfg, *args), noise)
        out["nonlinear"] = nl
    coef = dev.coefficients(d)
    e = dev.residual(d)
    out.update(dev.unpack(coef))
    out.update({"rms_before": _rms(d, bins), "rms_after": _rms(e, bins),
                "spread": np.array([e[:, k, bins[k]].std(axis=0).mean() for k in range(len(bins))]),
                "mean_residual_after": e.mean(axis=0)})
    joint = out.get("speaker_identifiable")
    out.update(_linear_rows(dev, coef, e, len(rec), speaker))
    if joint is not None:                      # the speaker curve judged jointly with the nonlinear parameters
        out["speaker_identifiable"] = joint
    if prior is not None:
        e0 = d0 - device_db(prior.gain_db, prior._ripple.reshape(len(prior.gain_db), 6), freqs)[None]
        out["rms_base"] = _rms(e0, bins)
        out["mean_residual_before"] = e0.mean(axis=0)
    stated = {"mic_gain_db": tuple(float(v) for v in out["gain"]),
              "mic_ripple_db": tuple(tuple(float(v) for v in row) for row in out["ripple"])}
    if speaker is not None:
        stated["speaker_response_db"] = tuple(float(v) for v in out["speaker"])
    out["config"] = dataclasses.replace(cfg, acoustics=dataclasses.replace(cfg.acoustics, **stated))
    return out


def _subset(n: int, k: int | None) -> np.ndarray:
    """``k`` indices spread evenly over ``range(n)`` (all when ``k`` is None or >= n)."""
    if k is None or k >= n:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, k).round().astype(int))


def acoustic_stage(config, ds, base: SimConfig, calibrated: SimConfig, surface: np.ndarray, tensions: np.ndarray,
                   mask: np.ndarray) -> dict:
    """Stage 3 of :func:`poe.calibrate.calibrate`: the acoustic parameters at the calibrated shapes.

    ``config``: the :class:`poe.calibrate.CalibrateConfig`; ``surface`` (N, v, 3) and ``tensions``
    (N, t) the replayed states of every sample of ``ds``; ``mask`` (N,) the compared inliers.
    """
    ac = config.acoustics
    params = [p for p in resolve_parameters(config.parameters, config.bounds) if p.stage == "acoustics"]
    idx = np.flatnonzero(mask)
    freqs = band_frequencies(ds.sr, ac.fmin, ac.fmax)
    rec = recorded_spectra(ds, idx, ac.fmin, ac.fmax)
    args = (ds.finger, surface[idx], np.asarray(ds.trajectory)[idx], tensions[idx], ds.n_clip, ac.fmin, ac.fmax)
    prior = AcousticModel(ds.finger, base.acoustics, seed=base.seed)
    return fit_acoustics_at(ac, calibrated, params, rec, args, freqs, prior=prior, n_boot=config.bootstrap,
                            seed=config.seed)
