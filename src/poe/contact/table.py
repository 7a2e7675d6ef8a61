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
and ``models/<row>/`` (each a saved :class:`~poe.contact.ContactEstimator`).

Run it with ``poe-eval --config configs/contact_table.yaml`` (the task registered by
:mod:`poe.experiments.contact_table`); config in :mod:`.table_config`, metrics in :mod:`.metrics`,
the figure in :mod:`.figure`, the Markdown in :mod:`.render`.
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from ..naming import slug as _slug
from .contrast import acoustic_contrast
from .figure import localisation_figure
from .metrics import auroc, bootstrap_metrics, by_mic_distance, contact_metrics, paired_differences
from .render import render_table
from .table_config import ContactRow, ContactTableSection

logger = logging.getLogger(__name__)

__all__ = ["ContactRow", "ContactTableSection", "auroc", "contact_metrics", "bootstrap_metrics", "mic_columns",
           "acoustic_contrast", "paired_differences", "render_table", "run_contact_table", "inference_cost"]


def _row_config(row: ContactRow, section: ContactTableSection, extra=()):
    from ..config import load_config
    from .config import ContactConfig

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
        metrics["by_mic_distance"] = by_mic_distance(arrays, truth, finger)
    return metrics, loc_err


def _fit_row(cfg, ds, train, out_dir: Path | None, features=None):
    """Fit one ContactConfig on ``train`` (fit/validation split inside it); returns (estimator, info)."""
    from ..data import validation_split
    from .estimator import ContactEstimator

    fit, val = validation_split(train, cfg.train.val_fraction, cfg.train.seed)
    est = ContactEstimator(cfg, ds.finger)
    t0 = time.perf_counter()
    info = est.fit(ds, fit, val, features=features)
    info["fit_seconds"] = time.perf_counter() - t0
    if out_dir is not None:
        est.save(out_dir)
    return est, info


def _skip_reason(cfg) -> str | None:
    from .backends import sklearn_available

    if cfg.method == "svm" and not sklearn_available():
        return "scikit-learn is not installed (pip install scikit-learn)"
    return None


def _reference(ds, train, test, truth, location: str) -> dict:
    """Chance levels: the mean training contact location (on the surface), depth and force for every contact."""
    from .surface import contact_targets, rest_projector

    t = contact_targets(ds, train, location=location)
    mean_loc, _, _ = rest_projector(ds.finger).project(np.nanmean(t.location[t.contact], axis=0)[None])
    err = np.linalg.norm(truth.location[truth.contact] - mean_loc, axis=1)
    depth = np.abs(truth.depth[truth.contact] - t.depth[t.contact].mean())
    force = None
    if truth.force is not None and t.force is not None:
        force = float(np.abs(truth.force[truth.contact] - t.force[t.contact].mean()).mean())
    return {"loc_median_mm": float(np.median(err)), "loc_p90_mm": float(np.percentile(err, 90)),
            "depth_mae_mm": float(depth.mean()), "force_mae_n": force, "auroc": 0.5}


def _row_result(row, sec, ds, train, test, truth, seed: int, out: Path, cache: dict):
    """Fit and score one row (and its ablation); returns (metrics, panel, paired entry) or a skip record."""
    from .estimator import ContactEstimator

    cfg = _row_config(row, sec)
    reason = _skip_reason(cfg)
    if reason:
        logger.warning("%s: skipped: %s", row.label, reason)
        return {"skipped": reason}, None, None, None
    key = (cfg.servo_inputs, repr(cfg.features))
    if key not in cache:  # features of every sample, shared by the rows and the ablation
        est = ContactEstimator(cfg, ds.finger)
        est.input.fit(ds)
        cache[key] = est.features(ds)
    x_all = cache[key]
    est, info = _fit_row(cfg, ds, train, out / "models" / _slug(row.label), x_all)
    metrics, loc_err = _score(est, ds, test, truth, sec, seed, x_all)
    metrics["fit"] = info
    logger.info("%s: AUROC %.3f, localisation median %.1f mm", row.label, metrics["auroc"], metrics["loc_median_mm"])
    ablation = _ablation(row, sec, ds, train, test, truth, seed, x_all) if row.label in sec.ablation else None
    panel = (row.label, truth.location[truth.contact], loc_err[truth.contact])
    return metrics, panel, (est.predict(x_all[test]).probability, loc_err), ablation


def run_contact_table(ds, sec: ContactTableSection, out: Path, *, seed: int = 0, split: str = "stored") -> dict:
    """Train every row on ``ds.split["train"]`` and score it (and the ablation) on ``ds.split["test"]``;
    write ``results.json``, ``table.md`` and the figure into ``out``; returns the results."""
    from .surface import contact_targets

    if not isinstance(sec, ContactTableSection):
        raise TypeError(f"sec: expected a ContactTableSection, got {type(sec).__name__}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    train, test = (np.asarray(ds.split[k], np.int64) for k in ("train", "test"))
    first = _row_config(sec.rows[0], sec)
    truth = contact_targets(ds, test, location=first.location_target)
    results = {"dataset": str(ds.path), "n_test": int(len(test)), "n_test_contacts": int(truth.contact.sum()),
               "location_target": truth.method, "has_force": truth.force is not None,
               "n_bootstrap": sec.n_bootstrap, "bootstrap_unit": sec.bootstrap_unit,
               "confidence": sec.confidence, "split": split, "rows": {}, "ablation": {},
               "reference": _reference(ds, train, test, truth, first.location_target)}
    panels, cache, paired = [], {}, {}
    for k, row in enumerate(sec.rows):
        metrics, panel, pair, ablation = _row_result(row, sec, ds, train, test, truth, seed + k, out, cache)
        results["rows"][row.label] = metrics
        if panel is not None:
            panels.append(panel)
            paired[row.label] = pair
        if ablation is not None:
            results["ablation"][row.label] = ablation
    if len(paired) > 1:
        ref = next(iter(paired))
        groups = ds.trajectory[test] if sec.bootstrap_unit == "trajectory" else np.arange(len(test))
        results["paired"] = {"reference": ref, "rows": paired_differences(
            {r: v[0] for r, v in paired.items()}, {r: v[1] for r, v in paired.items()}, truth.contact, groups,
            ref, sec.n_bootstrap, sec.confidence, seed)}
    pairs = [(a, b) for a, b in sec.paired_pairs if a in paired and b in paired]
    if pairs:
        groups = ds.trajectory[test] if sec.bootstrap_unit == "trajectory" else np.arange(len(test))
        results["paired_pairs"] = [{"row": a, "reference": b, **paired_differences(
            {b: paired[b][0], a: paired[a][0]}, {b: paired[b][1], a: paired[a][1]}, truth.contact, groups, b,
            sec.n_bootstrap, sec.confidence, seed)[a]} for a, b in pairs]
    if sec.contrast:
        results["contrast"] = _contrast(ds, first)
        if sec.contrast_kinds:
            results["contrast_kinds"] = {k: _contrast(ds, _row_config(sec.rows[0], sec, [f"features.kind={k}"]))
                                         for k in sec.contrast_kinds}
    if sec.figure and panels and truth.contact.any():
        localisation_figure(out / "localisation_error.png", panels, ds.finger)
    results["seconds"] = time.perf_counter() - t_start
    (out / "results.json").write_text(json.dumps(results, indent=1, default=float))
    (out / "table.md").write_text(render_table(results))
    return results


def _contrast(ds, cfg) -> dict | None:
    """:func:`acoustic_contrast` of every sample of ``ds`` with the audio features of ``cfg``: of each
    microphone's level block (dB power, ``|H1|`` or relative level; not the coherence or phase blocks)."""
    from ..audio.transfer import blocks_per_mic
    from .estimator import ContactEstimator
    from .surface import contact_targets
    from ..models.inputs import servo_inputs

    est = ContactEstimator(cfg, ds.finger)
    est.input.fit(ds)
    idx = np.arange(len(ds))
    t = contact_targets(ds, idx, location=cfg.location_target)
    if t.contact.all() or not t.contact.any():
        return None
    used = list(cfg.features.mics or range(ds.finger.n_mics))
    x = est.input(ds, idx)
    x = x.reshape(len(idx), len(used), blocks_per_mic(cfg.features.kind), -1)[:, :, 0, :].reshape(len(idx), -1)
    out = acoustic_contrast(x, servo_inputs(ds, idx), t.contact, ds.trajectory, t.location,
                            np.asarray(ds.finger.mic_positions)[used])
    out["kind"] = cfg.features.kind
    return out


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
    from .estimator import ContactEstimator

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




if __name__ == "__main__":  # python -m poe.contact.table MODEL_DIR DATASET.h5: per-frame predict cost
    import sys

    if len(sys.argv) != 3:
        raise SystemExit("usage: python -m poe.contact.table MODEL_DIR DATASET.h5")
    print(json.dumps(inference_cost(sys.argv[1], sys.argv[2]), indent=1))
