"""The contact table (issue 17): detection, localisation, depth and force from the six microphones.

Every estimator row (``configs/contact.yaml`` with overrides; by default the SVM baseline and poe's
multi-task MLP) is trained on the training split (early stopping and the detection threshold on
a validation part of it) and scored on the test split:

- detection: AUROC of the contact probability, and F1 at the validation threshold (best F1);
- localisation: Euclidean distance (mm, straight line, not geodesic) between the predicted and
  the true contact location on the rest outer surface, over the *true* contacts of the test split
  (whether detected or not): median and 90th percentile;
- depth (mm) and force (N, only when the file has ``contact_force``): mean absolute error on true
  contacts;
- each with a seeded percentile-bootstrap interval (resampling test trajectories, or samples);
- a microphone ablation: each microphone's features removed (``features.mics`` without it) and
  the estimator retrained;
- ``localisation_error.png``: the error of every true test contact at its place on the unrolled
  finger surface (azimuth, height), per estimator.

Outputs under ``<out_dir>/<name>/``: ``results.json``, ``table.md``, ``localisation_error.png``,
and ``models/<row>/`` (each a saved :class:`~poe.models.contact.ContactEstimator`).

Run it with ``python -m poe.experiments.contact_table --config configs/contact_table.yaml``.

(Longer than 400 lines: the configs, metrics, bootstrap, figure, table and runner of this one
experiment are kept together in the one module it owns.)
"""

from __future__ import annotations

import json
import logging
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from .config import DataSource

logger = logging.getLogger(__name__)

__all__ = ["ContactRow", "ContactTableSection", "ContactTableConfig", "auroc", "contact_metrics",
           "bootstrap_metrics", "mic_columns", "acoustic_contrast", "paired_differences", "run_contact_table", "inference_cost", "main"]

METRICS = ("auroc", "f1", "loc_median_mm", "loc_p90_mm", "depth_mae_mm", "force_mae_n")


@dataclass
class ContactRow:
    """One estimator of the table: a :class:`~poe.models.contact.ContactConfig` file plus overrides."""

    label: str
    config: str = "configs/contact.yaml"
    overrides: list[str] = field(default_factory=list)


def default_contact_rows() -> list[ContactRow]:
    return [ContactRow("SVM (baseline)", "configs/contact.yaml", ["method=svm"]),
            ContactRow("MLP (poe)", "configs/contact.yaml", ["method=mlp"])]


@dataclass
class ContactTableSection:
    """What the contact table computes.

    Attributes
    ----------
    rows : list of ContactRow
    train_overrides : list of str
        Applied to every row's config (e.g. ``["train.epochs=2"]`` in tests).
    ablation : list of str
        Labels of the rows retrained once per dropped microphone (empty: no ablation).
    n_bootstrap : int
        Bootstrap resamples (0: no intervals).
    bootstrap_unit : {"trajectory", "sample"}
        Resample whole test trajectories (samples of one contact episode are not independent) or
        single samples.
    confidence : float
    figure : bool
    contrast : bool
        Also describe what the audio carries about contact (:func:`acoustic_contrast`, all samples).
    """

    rows: list[ContactRow] = field(default_factory=default_contact_rows)
    train_overrides: list[str] = field(default_factory=list)
    ablation: list[str] = field(default_factory=lambda: ["SVM (baseline)", "MLP (poe)"])
    n_bootstrap: int = 10000
    bootstrap_unit: Literal["trajectory", "sample"] = "trajectory"
    confidence: float = 0.95
    figure: bool = True
    contrast: bool = True

    def __post_init__(self) -> None:
        labels = [r.label for r in self.rows]
        if not labels or len(set(labels)) != len(labels):
            raise ValueError(f"contact_table.rows: expected at least one row with unique labels, got {labels}")
        unknown = [a for a in self.ablation if a not in labels]
        if unknown:
            raise ValueError(f"contact_table.ablation: {unknown} are not row labels ({labels})")
        if self.n_bootstrap < 0 or not 0 < self.confidence < 1:
            raise ValueError(f"contact_table: expected n_bootstrap >= 0 and confidence in (0, 1), got "
                             f"{self.n_bootstrap}, {self.confidence}")


@dataclass
class ContactTableConfig:
    """``configs/contact_table.yaml``: the top level as :class:`~poe.experiments.config.EvalConfig`."""

    task: Literal["contact_table"] = "contact_table"
    name: str = "contact_table"
    out_dir: str = "runs"
    seed: int = 0
    split: Literal["stored", "trajectory"] = "stored"
    data: DataSource = field(default_factory=DataSource)
    contact_table: ContactTableSection = field(default_factory=ContactTableSection)

    def __post_init__(self) -> None:
        if not self.name or "/" in self.name:
            raise ValueError(f"name: expected a folder name without '/', got {self.name!r}")


# -- metrics ----------------------------------------------------------------------------
def auroc(score, label) -> float:
    """Area under the ROC curve (Mann-Whitney, ties counted half); NaN without both classes."""
    from scipy.stats import rankdata

    s, y = np.asarray(score, np.float64), np.asarray(label, bool)
    n_pos, n_neg = int(y.sum()), int((~y).sum())
    if not n_pos or not n_neg:
        return float("nan")
    r = rankdata(s)
    return float((r[y].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def _f1(pred, label) -> float:
    tp = int((pred & label).sum())
    denom = int(pred.sum() + label.sum())
    return 2 * tp / denom if denom else float("nan")


def contact_metrics(probability, predicted, label, loc_error, depth_error, force_error=None) -> dict:
    """The table's numbers for one set of samples.

    Parameters
    ----------
    probability : (n,) float
    predicted : (n,) bool
        Contact decisions at the validation threshold.
    label : (n,) bool
        True contact.
    loc_error, depth_error : (n,) float
        Absolute errors (mm); only entries with ``label`` count.
    force_error : (n,) float or None
    """
    y = np.asarray(label, bool)
    out = {"auroc": auroc(probability, y), "f1": _f1(np.asarray(predicted, bool), y)}
    hit = np.asarray(loc_error)[y]
    out["loc_median_mm"] = float(np.median(hit)) if len(hit) else float("nan")
    out["loc_p90_mm"] = float(np.percentile(hit, 90)) if len(hit) else float("nan")
    out["depth_mae_mm"] = float(np.mean(np.asarray(depth_error)[y])) if y.any() else float("nan")
    out["force_mae_n"] = (float(np.mean(np.asarray(force_error)[y])) if force_error is not None and y.any()
                          else None)
    return out


def bootstrap_metrics(arrays: dict, groups, n: int, confidence: float, seed: int) -> dict:
    """Percentile-bootstrap intervals ``{metric: [lo, hi]}`` of :func:`contact_metrics`.

    ``arrays``: the keyword arguments of :func:`contact_metrics` ((n_samples,) each); ``groups``
    (n_samples,) int: the resampled units (trajectory ids, or ``arange`` for samples).
    """
    if n <= 0:
        return {}
    groups = np.asarray(groups)
    units, inverse = np.unique(groups, return_inverse=True)
    members = [np.flatnonzero(inverse == u) for u in range(len(units))]
    rng = np.random.default_rng(seed)
    draws = {k: [] for k in METRICS}
    for _ in range(n):
        pick = np.concatenate([members[u] for u in rng.integers(0, len(units), len(units))])
        m = contact_metrics(**{k: (None if v is None else np.asarray(v)[pick]) for k, v in arrays.items()})
        for k in METRICS:
            draws[k].append(np.nan if m[k] is None else m[k])
    a = (1 - confidence) / 2
    out = {}
    for k, v in draws.items():
        v = np.asarray(v, np.float64)
        out[k] = None if np.all(np.isnan(v)) else [float(np.nanpercentile(v, 100 * a)),
                                                    float(np.nanpercentile(v, 100 * (1 - a)))]
    return out


def paired_differences(probability: dict, loc_error: dict, label, groups, reference: str, n: int,
                       confidence: float, seed: int) -> dict:
    """AUROC and localisation-median differences of every row minus row ``reference``, with paired
    percentile-bootstrap intervals (every row scored on the same resamples of ``groups``).

    ``probability``, ``loc_error``: ``{row: (n_samples,) array}`` (errors count where ``label``).
    Returns ``{row: {"d_auroc": float, "d_loc_median_mm": float, "ci": {...}}}`` without ``reference``.
    """
    y = np.asarray(label, bool)

    def stats(pick):
        out = {}
        for r in probability:
            e = np.asarray(loc_error[r])[pick][y[pick]]
            out[r] = (auroc(np.asarray(probability[r])[pick], y[pick]), float(np.median(e)) if len(e) else np.nan)
        return {r: (a - out[reference][0], m - out[reference][1]) for r, (a, m) in out.items() if r != reference}

    full = stats(np.arange(len(y)))
    units, inverse = np.unique(np.asarray(groups), return_inverse=True)
    members = [np.flatnonzero(inverse == u) for u in range(len(units))]
    rng = np.random.default_rng(seed)
    draws = [stats(np.concatenate([members[u] for u in rng.integers(0, len(units), len(units))])) for _ in range(n)]
    a = 100 * (1 - confidence) / 2
    res = {}
    for r, (da, dm) in full.items():
        d = np.array([[x[r][0], x[r][1]] for x in draws]).reshape(-1, 2)
        ci = {k: [float(np.nanpercentile(d[:, j], a)), float(np.nanpercentile(d[:, j], 100 - a))]
              for j, k in enumerate(("d_auroc", "d_loc_median_mm"))} if n else {}
        res[r] = {"d_auroc": float(da), "d_loc_median_mm": float(dm), "ci": ci}
    return res


# -- one estimator ----------------------------------------------------------------------
def _slug(label: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", label.lower()).strip("_")


def _row_config(row: ContactRow, section: ContactTableSection, extra=()):
    from ..config import load_config
    from ..models.contact import ContactConfig

    return load_config(ContactConfig, row.config, [*section.train_overrides, *row.overrides, *extra])


def _score(est, ds, test, truth, section, seed, features=None) -> tuple[dict, np.ndarray]:
    """Metrics and intervals of a fitted estimator on the test samples; also the location errors."""
    pred = est.predict_dataset(ds, test) if features is None else est.predict(features[test])
    loc_err = np.where(truth.contact, np.linalg.norm(pred.location - np.nan_to_num(truth.location), axis=1), np.nan)
    arrays = {"probability": pred.probability, "predicted": pred.contact, "label": truth.contact,
              "loc_error": loc_err, "depth_error": np.abs(pred.depth - truth.depth),
              "force_error": (None if pred.force is None or truth.force is None
                              else np.abs(pred.force - truth.force))}
    groups = ds.trajectory[test] if section.bootstrap_unit == "trajectory" else np.arange(len(test))
    metrics = contact_metrics(**arrays)
    metrics["ci"] = bootstrap_metrics(arrays, groups, section.n_bootstrap, section.confidence, seed)
    metrics["threshold"] = float(est.threshold)
    finger = getattr(ds, "finger", None)
    if finger is not None:
        metrics["by_mic_distance"] = _by_mic_distance(arrays, truth, finger)
    return metrics, loc_err


#: Bands (mm) of the distance from a true contact to the nearest microphone, for the breakdown.
MIC_BANDS = ((0.0, 12.0), (12.0, 24.0), (24.0, np.inf))


def _by_mic_distance(arrays, truth, finger) -> dict:
    """AUROC (the band's contacts against every contact-free sample) and localisation median per band
    of the contact's distance to the nearest microphone (the twin's probe damps mics within ~12 mm)."""
    y = truth.contact
    dist = np.full(len(y), np.nan)
    if y.any():
        dist[y] = np.linalg.norm(truth.location[y][:, None] - np.asarray(finger.mic_positions)[None], axis=2).min(1)
    out = {}
    for lo, hi in MIC_BANDS:
        band = y & (dist >= lo) & (dist < hi)
        keep = band | ~y
        name = f"{lo:g}-{hi:g} mm" if np.isfinite(hi) else f">= {lo:g} mm"
        out[name] = {"n": int(band.sum()), "auroc": auroc(arrays["probability"][keep], band[keep]),
                     "loc_median_mm": float(np.median(arrays["loc_error"][band])) if band.any() else None}
    return out


def _fit_row(cfg, ds, train, out_dir: Path | None, features=None):
    """Fit one ContactConfig on ``train`` (fit/validation split inside it); returns (estimator, info)."""
    from ..data import validation_split
    from ..models.contact import ContactEstimator

    fit, val = validation_split(train, cfg.train.val_fraction, cfg.train.seed)
    est = ContactEstimator(cfg, ds.finger)
    t0 = time.perf_counter()
    info = est.fit(ds, fit, val, features=features)
    info["fit_seconds"] = time.perf_counter() - t0
    if out_dir is not None:
        est.save(out_dir)
    return est, info


def _skip_reason(cfg) -> str | None:
    from ..models.contact_backends import sklearn_available

    if cfg.method == "svm" and not sklearn_available():
        return "scikit-learn is not installed (pip install scikit-learn)"
    return None


def _reference(ds, train, test, truth, location: str) -> dict:
    """Chance levels: the mean training contact location (on the surface), depth and force for every contact."""
    from ..models.contact_surface import contact_targets, rest_projector

    t = contact_targets(ds, train, location=location)
    mean_loc, _, _ = rest_projector(ds.finger).project(np.nanmean(t.location[t.contact], axis=0)[None])
    err = np.linalg.norm(truth.location[truth.contact] - mean_loc, axis=1)
    depth = np.abs(truth.depth[truth.contact] - t.depth[t.contact].mean())
    force = None
    if truth.force is not None and t.force is not None:
        force = float(np.abs(truth.force[truth.contact] - t.force[t.contact].mean()).mean())
    return {"loc_median_mm": float(np.median(err)), "loc_p90_mm": float(np.percentile(err, 90)),
            "depth_mae_mm": float(depth.mean()), "force_mae_n": force, "auroc": 0.5}


def acoustic_contrast(audio, servo, contact, trajectory, location, mic_positions, *, k: int = 10,
                      max_servo_ticks: float = 8.0) -> dict:
    """What the audio carries about contact (a description of the data, no learner): the feature
    change caused by contact at a fixed servo state against the spread the servo state leaves.

    Parameters
    ----------
    audio : (n, m * f) float
        Acoustic features (dB), one block of ``f`` values per microphone, of every sample.
    servo : (n, 2) float
    contact : (n,) bool
    trajectory : (n,) int
        Samples in time order within each trajectory.
    location : (n, 3) float
        Rest-surface contact locations (NaN without contact).
    mic_positions : (m, 3) float
    k : int
        Neighbours of the contact-free reference.
    max_servo_ticks : float
        A contact is paired with the last contact-free sample before its episode in the same
        trajectory when their encoder positions differ by at most this (the hold it began in).

    Returns
    -------
    dict: ``effect`` per band of the contact's distance to the nearest microphone (n, the median
    per-microphone mean dB change at the nearest microphone, its median ``|.|`` at the other
    microphones, the median per-bin RMS change), and ``floor``: the same quantities for
    contact-free samples against the mean of their ``k`` nearest contact-free samples of *other*
    trajectories in standardised servo space (what the servo state does not explain), plus the
    across-sample std of the contact-free features (per bin and per-microphone mean).
    """
    x, s = np.asarray(audio, np.float64), np.asarray(servo, np.float64)
    y, traj = np.asarray(contact, bool), np.asarray(trajectory)
    mics = np.asarray(mic_positions, np.float64)
    m = len(mics)
    mic_mean = lambda a: a.reshape(len(a), m, -1).mean(2)
    rms = lambda a: np.sqrt((a ** 2).mean(1))
    pairs = []
    for i in np.flatnonzero(y):
        j = i - 1
        while j >= 0 and traj[j] == traj[i] and y[j]:
            j -= 1
        if j >= 0 and traj[j] == traj[i] and np.abs(s[i] - s[j]).max() <= max_servo_ticks:
            pairs.append((i, j))
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    change = x[pairs[:, 0]] - x[pairs[:, 1]]
    dist = np.linalg.norm(np.asarray(location)[pairs[:, 0]][:, None] - mics[None], axis=2)
    near, dmin = dist.argmin(1), dist.min(1)
    at = mic_mean(change)
    is_near = np.eye(m, dtype=bool)[near]
    effect = {}
    for lo, hi in MIC_BANDS:
        b = (dmin >= lo) & (dmin < hi)
        name = f"{lo:g}-{hi:g} mm" if np.isfinite(hi) else f">= {lo:g} mm"
        effect[name] = {"n": int(b.sum()),
                        "nearest_mic_db": float(np.median(at[b, near[b]])) if b.any() else None,
                        "other_mics_abs_db": float(np.median(np.abs(at[b][~is_near[b]]))) if b.any() else None,
                        "per_bin_rms_db": float(np.median(rms(change[b]))) if b.any() else None}
    free = np.flatnonzero(~y)
    z = (s - s[free].mean(0)) / np.where(s[free].std(0) > 0, s[free].std(0), 1.0)
    res = []
    for i in free:
        c = free[traj[free] != traj[i]]
        near_k = c[np.argsort(((z[c] - z[i]) ** 2).sum(1))[:k]]
        res.append(x[i] - x[near_k].mean(0))
    res = np.asarray(res)
    floor = {"n": len(free), "mic_abs_db": float(np.median(np.abs(mic_mean(res)))),
             "per_bin_rms_db": float(np.median(rms(res))),
             "spread_per_bin_db": float(np.sqrt((x[free].std(0) ** 2).mean())),
             "spread_mic_mean_db": float(np.sqrt((mic_mean(x[free]).std(0) ** 2).mean()))}
    return {"pairs": len(pairs), "k": int(k), "effect": effect, "floor": floor}


def _contrast_lines(c: dict) -> list[str]:
    f = c["floor"]
    lines = ["", (f"What the audio carries about contact (all {c['pairs']} contacts paired with the contact-free "
                  "sample their episode began from, same servo state; no learner): per-microphone mean dB change"),
             "", ("| nearest mic | n | change at the nearest mic (dB) | |change| at the other mics (dB) | "
                  "per-bin RMS change (dB) |"), "|---|---:|---:|---:|---:|"]
    for name, e in c["effect"].items():
        if e["n"]:
            lines.append(f"| {name} | {e['n']} | {e['nearest_mic_db']:+.2f} | {e['other_mics_abs_db']:.2f} | "
                         f"{e['per_bin_rms_db']:.2f} |")
    lines.append(f"| contact-free floor: a sample against its {c['k']} nearest contact-free samples of other "
                 f"trajectories in servo space | {f['n']} | | {f['mic_abs_db']:.2f} (per mic) | "
                 f"{f['per_bin_rms_db']:.2f} |")
    lines.append(f"| contact-free spread across samples (std) | | | {f['spread_mic_mean_db']:.2f} (per mic) | "
                 f"{f['spread_per_bin_db']:.2f} |")
    return lines


# -- figure and table -------------------------------------------------------------------
def _figure(path: Path, panels: list[tuple[str, np.ndarray, np.ndarray]], finger) -> Path:
    """Localisation error (colour) of the true test contacts at (azimuth, height), one panel per row."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..models.contact_surface import height_azimuth

    cols = min(4, len(panels))  # at most four panels a row
    rows = -(-len(panels) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.6 * rows), squeeze=False, sharey=True,
                             layout="constrained")
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    vmax = max(float(np.nanpercentile(e, 95)) for _, _, e in panels if np.isfinite(e).any())
    h_mic, az_mic = height_azimuth(finger.mic_positions)
    for ax, (label, loc, err) in zip(axes.flat, panels):
        h, az = height_azimuth(loc)
        sc = ax.scatter(az, h, c=err, cmap="viridis", vmin=0, vmax=vmax, s=22, edgecolors="k", linewidths=0.3)
        ax.scatter(az_mic, h_mic, marker="^", c="red", s=50, label="microphones")
        for i, (a, z) in enumerate(zip(az_mic, h_mic)):
            ax.annotate(f"mic{i + 1}", (a, z), textcoords="offset points", xytext=(4, 4), fontsize=7, color="red")
        ax.set_title(f"{label}\nmedian {np.nanmedian(err):.1f} mm", fontsize=9)
        ax.set_xlabel("azimuth (deg)")
        ax.set_xlim(-180, 180)
        ax.set_xticks([-180, -90, 0, 90, 180])
    for row in axes:
        row[0].set_ylabel("height above the base (mm)")
    axes[0][0].legend(loc="lower left", fontsize=7)
    fig.colorbar(sc, ax=axes.ravel().tolist(), label="localisation error (mm, Euclidean, rest surface)")
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def _cell(m: dict, key: str, fmt: str) -> str:
    v = m.get(key)
    if v is None or (isinstance(v, float) and np.isnan(v)):
        return "—"
    ci = (m.get("ci") or {}).get(key)
    return f"{v:{fmt}}" + (f" [{ci[0]:{fmt}}, {ci[1]:{fmt}}]" if ci else "")


def render_table(results: dict) -> str:
    """Markdown of the main table, the reference line and the microphone ablation."""
    lines = [f"Test split: {results['n_test']} samples, {results['n_test_contacts']} with contact; "
             f"{int(100 * results['confidence'])} % bootstrap intervals, resampling test "
             f"{'trajectories' if results['bootstrap_unit'] == 'trajectory' else 'samples'} "
             f"({results['n_bootstrap']} resamples). Localisation: Euclidean distance on the rest surface (mm), "
             f"true contacts; location target: {results['location_target']}.", "",
             "| estimator | AUROC | F1 | loc. median (mm) | loc. p90 (mm) | depth MAE (mm) | force MAE (N) |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for label, m in results["rows"].items():
        if "skipped" in m:
            lines.append(f"| {label} | skipped: {m['skipped']} | | | | | |")
            continue
        lines.append(f"| {label} | {_cell(m, 'auroc', '.3f')} | {_cell(m, 'f1', '.3f')} | "
                     f"{_cell(m, 'loc_median_mm', '.1f')} | {_cell(m, 'loc_p90_mm', '.1f')} | "
                     f"{_cell(m, 'depth_mae_mm', '.2f')} | {_cell(m, 'force_mae_n', '.2f')} |")
    ref = results["reference"]
    force = "" if ref.get("force_mae_n") is None else f"{ref['force_mae_n']:.2f}"
    lines.append(f"| chance (mean training location, depth and force) | 0.5 | | {ref['loc_median_mm']:.1f} | "
                 f"{ref['loc_p90_mm']:.1f} | {ref['depth_mae_mm']:.2f} | {force} |")
    bands = [(label, m["by_mic_distance"]) for label, m in results["rows"].items() if "by_mic_distance" in m]
    if bands:
        names = list(bands[0][1])
        lines += ["", "By the true contact's distance to the nearest microphone (AUROC: these contacts against "
                  "every contact-free test sample):", "",
                  "| estimator | " + " | ".join(f"{n}: n, AUROC, loc. median" for n in names) + " |",
                  "|---|" + "---:|" * len(names)]
        for label, b in bands:
            cells = [f"{b[n]['n']}, {b[n]['auroc']:.3f}, " + (f"{b[n]['loc_median_mm']:.1f}" if b[n]['n'] else "—")
                     if b[n]["n"] else "0" for n in names]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    if results["ablation"]:
        lines += ["", "Microphone ablation (the microphone's features removed, estimator retrained):", "",
                  "| estimator | without | AUROC | loc. median (mm) | depth MAE (mm) |", "|---|---|---:|---:|---:|"]
        for label, per_mic in results["ablation"].items():
            for mic, m in per_mic.items():
                lines.append(f"| {label} | {mic} | {_cell(m, 'auroc', '.3f')} | {_cell(m, 'loc_median_mm', '.1f')} | "
                             f"{_cell(m, 'depth_mae_mm', '.2f')} |")
    if results.get("paired"):
        ref = results["paired"]["reference"]
        lines += ["", f"Paired differences against {ref} (every row on the same bootstrap resamples):", "",
                  f"| estimator | AUROC minus {ref}'s | loc. median minus {ref}'s (mm) |", "|---|---:|---:|"]
        for label, m in results["paired"]["rows"].items():
            m2 = {"a": m["d_auroc"], "l": m["d_loc_median_mm"],
                  "ci": {"a": m["ci"].get("d_auroc"), "l": m["ci"].get("d_loc_median_mm")}}
            lines.append(f"| {label} | {_cell(m2, 'a', '+.3f')} | {_cell(m2, 'l', '+.1f')} |")
    if results.get("contrast"):
        lines += _contrast_lines(results["contrast"])
    return "\n".join(lines) + "\n"


# -- the experiment ---------------------------------------------------------------------
def _splits(cfg: ContactTableConfig, ds) -> tuple[np.ndarray, np.ndarray]:
    from ..data import trajectory_split

    s = ds.split if cfg.split == "stored" else trajectory_split(ds.trajectory, 0.2, cfg.seed)
    return np.asarray(s["train"], np.int64), np.asarray(s["test"], np.int64)


def run_contact_table(config: ContactTableConfig, *, progress: bool = True) -> tuple[dict, Path]:
    """Train and score every row (and the ablation); write the outputs. Returns (results, out folder)."""
    from ..data import open_dataset
    from ..models.contact import ContactEstimator
    from ..models.contact_surface import contact_targets
    from .data_source import resolve_dataset

    if not isinstance(config, ContactTableConfig):
        raise TypeError(f"config: expected a ContactTableConfig, got {type(config).__name__}")
    sec = config.contact_table
    out = Path(config.out_dir) / config.name
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    with open_dataset(resolve_dataset(config.data, progress=progress)) as ds:
        train, test = _splits(config, ds)
        first = _row_config(sec.rows[0], sec)
        truth = contact_targets(ds, test, location=first.location_target)
        results = {"dataset": str(ds.path), "n_test": int(len(test)), "n_test_contacts": int(truth.contact.sum()),
                   "location_target": truth.method, "has_force": truth.force is not None,
                   "n_bootstrap": sec.n_bootstrap, "bootstrap_unit": sec.bootstrap_unit,
                   "confidence": sec.confidence, "split": config.split, "rows": {}, "ablation": {},
                   "reference": _reference(ds, train, test, truth, first.location_target)}
        panels, cache, paired = [], {}, {}
        for k, row in enumerate(sec.rows):
            cfg = _row_config(row, sec)
            reason = _skip_reason(cfg)
            if reason:
                logger.warning("%s: skipped: %s", row.label, reason)
                results["rows"][row.label] = {"skipped": reason}
                continue
            key = (cfg.servo_inputs, repr(cfg.features))
            if key not in cache:  # features of every sample, shared by the rows and the ablation
                est = ContactEstimator(cfg, ds.finger)
                est.input.fit(ds)
                cache[key] = est.features(ds)
            x_all = cache[key]
            est, info = _fit_row(cfg, ds, train, out / "models" / _slug(row.label), x_all)
            metrics, loc_err = _score(est, ds, test, truth, sec, config.seed + k, x_all)
            metrics["fit"] = info
            results["rows"][row.label] = metrics
            logger.info("%s: AUROC %.3f, localisation median %.1f mm", row.label, metrics["auroc"],
                        metrics["loc_median_mm"])
            panels.append((row.label, truth.location[truth.contact], loc_err[truth.contact]))
            paired[row.label] = (est.predict(x_all[test]).probability, loc_err)
            if row.label in sec.ablation:
                results["ablation"][row.label] = _ablation(row, sec, ds, train, test, truth, config.seed + k, x_all)
        if len(paired) > 1:
            ref = next(iter(paired))
            groups = ds.trajectory[test] if sec.bootstrap_unit == "trajectory" else np.arange(len(test))
            results["paired"] = {"reference": ref, "rows": paired_differences(
                {r: v[0] for r, v in paired.items()}, {r: v[1] for r, v in paired.items()}, truth.contact, groups,
                ref, sec.n_bootstrap, sec.confidence, config.seed)}
        if sec.contrast:
            results["contrast"] = _contrast(ds, first)
        if sec.figure and panels and truth.contact.any():
            _figure(out / "localisation_error.png", panels, ds.finger)
    results["seconds"] = time.perf_counter() - t_start
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    (out / "table.md").write_text(render_table(results))
    return results, out


def _contrast(ds, cfg) -> dict | None:
    """:func:`acoustic_contrast` of every sample of ``ds`` with the audio features of ``cfg``."""
    from ..models.contact import ContactEstimator
    from ..models.contact_surface import contact_targets
    from ..models.inputs import servo_inputs

    est = ContactEstimator(cfg, ds.finger)
    est.input.fit(ds)
    idx = np.arange(len(ds))
    t = contact_targets(ds, idx, location=cfg.location_target)
    if t.contact.all() or not t.contact.any():
        return None
    used = list(cfg.features.mics or range(ds.finger.n_mics))
    return acoustic_contrast(est.input(ds, idx), servo_inputs(ds, idx), t.contact, ds.trajectory, t.location,
                             np.asarray(ds.finger.mic_positions)[used])


def mic_columns(x_all, used_mics, keep, n_servo: int = 0) -> np.ndarray:
    """Columns of features ``x_all`` (n, d) made with microphones ``used_mics`` that belong to ``keep``.

    The feature vector is one block of ``n_freqs`` values per microphone, in ``used_mics`` order,
    followed by ``n_servo`` servo values (kept).
    """
    n_freqs = (x_all.shape[1] - n_servo) // len(used_mics)
    cols = [np.arange(n_freqs) + n_freqs * used_mics.index(m) for m in keep]
    cols.append(np.arange(x_all.shape[1] - n_servo, x_all.shape[1]))
    return x_all[:, np.concatenate(cols)]


def _ablation(row, sec, ds, train, test, truth, seed, x_all) -> dict:
    """Each microphone's features removed and the row retrained (no checkpoint written)."""
    full = _row_config(row, sec)
    used = list(full.features.mics or range(ds.finger.n_mics))
    per_mic = {}
    for m in used:
        keep = [i for i in used if i != m]
        cfg = _row_config(row, sec, [f"features.mics={keep}"])
        x = mic_columns(x_all, used, keep, 2 if cfg.servo_inputs else 0)
        est, _ = _fit_row(cfg, ds, train, None, x)
        metrics, _ = _score(est, ds, test, truth, sec, seed, x)
        per_mic[f"mic{m + 1}"] = metrics
        logger.info("%s without mic%d: AUROC %.3f, localisation median %.1f mm", row.label, m + 1,
                    metrics["auroc"], metrics["loc_median_mm"])
    return per_mic


def inference_cost(model_dir, dataset, *, frames: int = 200, repeats: int = 7) -> dict:
    """Per-frame cost (ms) of ``ContactEstimator.predict`` on one feature vector, one torch thread.

    Returns wall-clock and process CPU time, median and minimum over ``repeats`` runs of ``frames``
    frames (test-split features of ``dataset``; features themselves are shared with the shape model
    and not counted).
    """
    import torch

    from ..data import open_dataset
    from ..models.contact import ContactEstimator

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        est = ContactEstimator.load(model_dir)
        with open_dataset(dataset) as ds:
            x = est.features(ds, ds.split["test"][:frames])
        for row in x[:20]:
            est.predict(row)
        wall, cpu = [], []
        for _ in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            for row in x:
                est.predict(row)
            wall.append(1e3 * (time.perf_counter() - t0) / len(x))
            cpu.append(1e3 * (time.process_time() - c0) / len(x))
    finally:
        torch.set_num_threads(threads)
    return {"method": est.config.method, "frames": int(len(x)), "repeats": repeats,
            "wall_ms_median": float(np.median(wall)), "wall_ms_min": float(min(wall)),
            "cpu_ms_median": float(np.median(cpu)), "cpu_ms_min": float(min(cpu))}


def main(argv=None) -> int:
    """``python -m poe.experiments.contact_table --config configs/contact_table.yaml [key=value ...]``."""
    import argparse
    import sys

    from ..config import load_config

    p = argparse.ArgumentParser(prog="python -m poe.experiments.contact_table", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True)
    p.add_argument("overrides", nargs="*")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--bench", metavar="MODEL_DIR", help="only time ContactEstimator.predict per frame (one thread) "
                   "for a saved estimator, on the config's dataset")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s", datefmt="%H:%M:%S")
    try:
        cfg = load_config(ContactTableConfig, args.config, args.overrides)
    except (OSError, ValueError) as exc:
        print(f"contact_table: {exc}", file=sys.stderr)
        return 2
    if args.bench:
        from .data_source import resolve_dataset

        print(json.dumps(inference_cost(args.bench, resolve_dataset(cfg.data, progress=False)), indent=1))
        return 0
    results, out = run_contact_table(cfg, progress=not args.no_progress)
    print((out / "table.md").read_text())
    print(f"results in {out}/ ({results['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
