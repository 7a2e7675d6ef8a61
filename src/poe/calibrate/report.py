"""What ``poe-calibrate`` writes: the calibrated SimConfig YAML, results.json, report.md, figures."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from ..config import config_to_dict, save_config
from ..sim.config import SimConfig
from .config import CalibrateConfig

logger = logging.getLogger(__name__)

__all__ = ["write_outputs"]


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    return x


def _mechanics_rows(mech: dict | None) -> list[dict]:
    if mech is None:
        return []
    fit, ident, iv = mech["fit"], mech["identifiability"], mech["intervals"]
    rows = []
    for k, p in enumerate(fit.params):
        rows.append({"name": p.name, "unit": p.unit, "bounds": list(p.bounds), "start": fit.start[k],
                     "estimate": fit.estimate[k], "interval95": None if iv is None else list(iv[k]),
                     "fisher_sd": ident["sd_scaled"][k] * p.span, "identifiable": ident["identifiable"][k],
                     "at_bound": bool(min(fit.u[k], 1 - fit.u[k]) < 1e-3),
                     "interval95_by_method": {m: list(v[k]) for m, v in mech.get("intervals_by_method", {}).items()}})
    return rows


def _acoustic_extra(acoustic: dict) -> dict:
    """The acoustic stage's additions: speaker response, closed-form Fisher sds, the nonlinear fit's rows."""
    out = {k: acoustic[k] for k in ("speaker", "rms_linear_only", "gain_fisher_sd", "ripple_fisher_sd",
                                    "speaker_fisher_sd", "speaker_identifiable", "gain_sd_joint", "speaker_sd_joint")
           if acoustic.get(k) is not None}
    nl = acoustic.get("nonlinear")
    if nl is not None:
        ident, known = nl["identifiability"], nl["identifiability_known_device"]
        out["nonlinear"] = {"n_renders": nl["n_renders"], "n_samples": nl["n_samples"], "cost_start": nl["cost_start"],
                            "cost": nl["cost"], "message": nl["message"], "identifiability": ident,
                            "identifiability_known_device": known, "kept_at_base": nl["kept_at_base"]}
        out["parameters"] = [{"name": p.name, "unit": p.unit, "bounds": list(p.bounds), "start": nl["start"][k],
                              "estimate": nl["estimate"][k], "fisher_sd": ident["sd_scaled"][k] * p.span,
                              "halfwidth95": 1.96 * ident["sd_scaled"][k] * p.span,
                              "halfwidth95_sandwich": 1.96 * ident["sd_sandwich_scaled"][k] * p.span,
                              "halfwidth95_known_device": 1.96 * known["sd_scaled"][k] * p.span,
                              "identifiable": ident["identifiable"][k],
                              "written": float(nl["written"][k]),    # into the calibrated config
                              "interval95": None if "interval95" not in nl else list(nl["interval95"][k]),
                              "at_bound": bool(min(nl["u"][k], 1 - nl["u"][k]) < 1e-3)}
                             for k, p in enumerate(nl["params"])]
    return out


def _iv(iv) -> str:
    return "-" if iv is None else f"[{iv[0]:.3g}, {iv[1]:.3g}]"


def _acoustic_md(a: dict) -> list[str]:
    lines = []
    if a.get("speaker") is not None:
        lines += ["Speaker response (dB on the ripple basis c1, s1, c2, s2, c3, s3; gauge: the mics' ripples sum "
                  f"to 0): {', '.join(f'{v:+.2f}' for v in a['speaker'])}; identifiable: "
                  f"{a.get('speaker_identifiable')}.", ""]
    if "parameters" in a:
        nl = a["nonlinear"]
        lines += [f"Acoustic parameters (bounded least squares, {nl['n_renders']} renders of {nl['n_samples']} "
                  f"samples, no FEM; Jacobian rank {nl['identifiability']['rank']} of "
                  f"{nl['identifiability']['n_parameters']} with gains / ripple / speaker free):", "",
                  "| parameter | bounds | start | estimate | 95 % interval (bootstrap) | 95 % half-width (Fisher) | "
                  "same, device known | same, robust (per clip) | identifiable |", "|---|---|---|---|---|---|---|---|---|"]
        for p in a["parameters"]:
            lines.append(f"| {p['name']} ({p['unit']}) | [{p['bounds'][0]:g}, {p['bounds'][1]:g}] | {p['start']:.3g} | "
                         f"{p['estimate']:.3g}{' (at bound)' if p['at_bound'] else ''} | {_iv(p['interval95'])} | "
                         f"{p['halfwidth95']:.2g} | "
                         f"{p['halfwidth95_known_device']:.2g} | {p['halfwidth95_sandwich']:.2g} | "
                         f"{'yes' if p['identifiable'] else 'no'} |")
        if nl.get("kept_at_base"):
            lines += ["", "Not identifiable, so the calibrated config keeps the base value (`acoustics.unidentified: "
                      "base`): " + ", ".join(nl["kept_at_base"]) + "."]
        lines += ["", "RMS residual per mic with the closed form alone at the start values: "
                  + ", ".join(f"{v:.2f}" for v in a["rms_linear_only"]) + " dB.", ""]
    return lines


def _results(config, data, base, calibrated, mech, acoustic, summary, left, timing) -> dict:
    res = {"data": str(data), "base": config.base, "calibrated_config": f"{config.name}.yaml",
           "calibrate_config": config_to_dict(config), "samples": left, "timing": timing,
           "parameters": _mechanics_rows(mech),
           "residuals": {k: {q: v for q, v in s.items() if not q.startswith("per_sample")} for k, s in summary.items()}}
    b, a = summary["before"], summary["after"]
    res["residuals"]["reduction"] = {"marker_rms": 1 - a["marker_rms_mm"] / max(b["marker_rms_mm"], 1e-12),
                                     "cloud_to_surface": 1 - a["cloud_to_surface_mm"] / max(b["cloud_to_surface_mm"], 1e-12)}
    if mech is not None:
        fit = mech["fit"]
        res["mechanics"] = {"n_replays": fit.n_replays, "cost_start": fit.cost_start, "cost": fit.cost,
                            "message": fit.message, "identifiability": mech["identifiability"],
                            "interval_method": mech.get("interval_method", "bootstrap")}
    if acoustic is not None:
        res["acoustics"] = {k: acoustic[k] for k in ("gain", "ripple", "rms_base", "rms_before", "rms_after", "spread", "n_bins")}
        res["acoustics"]["band_hz"] = [float(acoustic["freqs"][0]), float(acoustic["freqs"][-1])]
        res["acoustics"].update(_acoustic_extra(acoustic))
    return _jsonable(res)


def _report_md(res: dict) -> str:
    s, r = res["samples"], res["residuals"]
    lines = [f"# Calibration of `{res['base']}` to `{res['data']}`", "",
             f"{s['n_compared']} contact-free samples compared in {s['n_trajectories']} trajectories "
             f"({s['n_replayed']} replayed; {len(s['contact_left_out'])} contact samples and "
             f"{len(s['outliers'])} outliers left out: {s['outliers'][:20]}). Wall time {res['timing']['total_s']:.0f} s "
             f"(mechanics {res['timing']['mechanics_s']:.0f} s).", "",
             "| residual (compared, inlier samples) | before | after | reduction |", "|---|---|---|---|",
             f"| marker RMS (mm) | {r['before']['marker_rms_mm']:.3f} | {r['after']['marker_rms_mm']:.3f} | "
             f"{100 * r['reduction']['marker_rms']:.0f} % |",
             f"| cloud-to-surface mean (mm) | {r['before']['cloud_to_surface_mm']:.3f} | "
             f"{r['after']['cloud_to_surface_mm']:.3f} | {100 * r['reduction']['cloud_to_surface']:.0f} % |", ""]
    if res["parameters"]:
        ident = res["mechanics"]["identifiability"]
        lines += [f"Mechanics: {res['mechanics']['n_replays']} FEM replays; Jacobian rank {ident['rank']} of "
                  f"{ident['n_parameters']} (singular values {', '.join(f'{v:.3g}' for v in ident['singular_values'])}).", "",
                  "| parameter | bounds | start | estimate | 95 % interval "
                  f"({res['mechanics']['interval_method']}) | Fisher sd | identifiable |",
                  "|---|---|---|---|---|---|---|"]
        for p in res["parameters"]:
            iv = "-" if p["interval95"] is None else f"[{p['interval95'][0]:.3g}, {p['interval95'][1]:.3g}]"
            lines.append(f"| {p['name']} ({p['unit']}) | [{p['bounds'][0]:g}, {p['bounds'][1]:g}] | {p['start']:.3g} | "
                         f"{p['estimate']:.3g}{' (at bound)' if p['at_bound'] else ''} | {iv} | {p['fisher_sd']:.2g} | "
                         f"{'yes' if p['identifiable'] else 'no'} |")
        lines.append("")
    if "acoustics" in res:
        a = res["acoustics"]
        lines += ["Acoustics (closed form, dB re the twin without device constants, band "
                  f"{a['band_hz'][0]:.0f}-{a['band_hz'][1]:.0f} Hz):", "",
                  "| mic | gain (dB) | bins used | RMS residual base twin | no device | fitted | across-sample sd |",
                  "|---|---|---|---|---|---|---|"]
        for m in range(len(a["gain"])):
            lines.append(f"| mic{m + 1} | {a['gain'][m]:+.2f} | {a['n_bins'][m]} | {a['rms_base'][m]:.2f} | {a['rms_before'][m]:.2f} | "
                         f"{a['rms_after'][m]:.2f} | {a['spread'][m]:.2f} |")
        lines.append("")
        lines += _acoustic_md(a)
    if "noise" in res:
        n, s, t = res["noise"]["levels"], res["noise"]["feature_snr"], res["noise"]["calibrated_twin_feature_snr"]
        lines += [f"Noise model (repeatability recording): self-noise {n['self_noise']:.4g}, room noise "
                  f"{n['room_noise']:.4g} (full scale), servo whine {n['servo_noise']:.4g} full scale per N. Feature "
                  f"signal-to-noise (between-pose / within-pose distance, {s['n_poses']} poses): recording "
                  f"{s['snr']:.2f}, calibrated twin {t['snr']:.2f}.", ""]
    else:
        lines += ["Noise model not fitted (no repeatability recording given): the base twin's levels are kept.", ""]
    lines += ["Never fitted: the temperature drift, the camera extrinsics (docs/calibration.md); the acoustic "
              "parameters only where the config's `parameters` names them.", ""]
    return "\n".join(lines)


def _figures(out: Path, mech, summary, acoustic) -> list[str]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - matplotlib is a core dependency
        return []
    made = []
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    for k, key in enumerate(("per_sample_marker_rms", "per_sample_cloud")):
        for label in ("before", "after"):
            v = summary[label][key]
            ax[k].hist(v[np.isfinite(v)], bins=30, alpha=0.6, label=label)
        ax[k].set_xlabel(["marker RMS per sample (mm)", "cloud-to-surface per sample (mm)"][k])
        ax[k].legend()
    fig.tight_layout()
    fig.savefig(out / "residuals.png", dpi=120)
    plt.close(fig)
    made.append("residuals.png")
    if mech is not None:
        fit, iv = mech["fit"], mech["intervals"]
        fig, ax = plt.subplots(figsize=(6, 0.45 * len(fit.params) + 1))
        for k, p in enumerate(fit.params):
            scale = lambda v: (v - p.bounds[0]) / p.span  # noqa: E731 - position within the bounds
            ax.plot([0, 1], [k, k], color="0.85", lw=6)
            if iv is not None:
                ax.plot([scale(iv[k, 0]), scale(iv[k, 1])], [k, k], color="C0", lw=3)
            ax.plot(scale(fit.start[k]), k, "x", color="C3")
            ax.plot(scale(fit.estimate[k]), k, "o", color="C0")
        ax.set_yticks(range(len(fit.params)), [p.name for p in fit.params])
        ax.set_xlabel(f"position within the bounds (x start, o estimate, bar 95 % {mech.get('interval_method', '')})")
        fig.tight_layout()
        fig.savefig(out / "parameters.png", dpi=120)
        plt.close(fig)
        made.append("parameters.png")
    if acoustic is not None:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        for m in range(acoustic["mean_residual_before"].shape[0]):
            ax.plot(acoustic["freqs"], acoustic["mean_residual_before"][m], color=f"C{m}", alpha=0.4)
            ax.plot(acoustic["freqs"], acoustic["mean_residual_after"][m], color=f"C{m}")
        ax.set_xscale("log")
        ax.set_xlabel("Hz")
        ax.set_ylabel("mean dB residual (faint: no device; solid: fitted)")
        fig.tight_layout()
        fig.savefig(out / "acoustic_residuals.png", dpi=120)
        plt.close(fig)
        made.append("acoustic_residuals.png")
    return made


def write_outputs(out: Path, config: CalibrateConfig, data, base: SimConfig, calibrated: SimConfig, mech, acoustic,
                  summary: dict, left: dict, timing: dict, noise: dict | None = None) -> dict:
    """Write ``<name>.yaml``, ``results.json``, ``report.md`` and figures into ``out``; return the results."""
    out.mkdir(parents=True, exist_ok=True)
    save_config(calibrated, out / f"{config.name}.yaml")
    res = _results(config, data, base, calibrated, mech, acoustic, summary, left, timing)
    if noise is not None:
        res["noise"] = _jsonable(noise)
    res["figures"] = _figures(out, mech, summary, acoustic)
    (out / "results.json").write_text(json.dumps(res, indent=2))
    (out / "report.md").write_text(_report_md(res))
    logger.info("wrote %s", out)
    return res
