"""Score a poe-calibrate run against the stand-in it calibrated (evaluation only: reads the stand-in's config).

    python scripts/calibration_check.py --run runs/calib_a --standin configs/sim/robot_a.yaml --data robot_a.h5

Prints, per fitted parameter, the error against the stand-in's true value (relative to the true
value, and to the bound range) and the residual floor: the marker RMS / cloud-to-surface distance
of the twin with the stand-in's *true* mechanics (its whole config, physics outside the calibrated
family included) on the same compared samples, so that the share of
the *removable* residual that the calibration removed, (before - after) / (before - floor), can be
read beside the raw reduction.

Then the residuals the way the issue's target words them (:mod:`poe.calibrate.check`; the stand-in's
recording stores its true meshes): the **shape** at equal servo state (each twin's replayed surface
against the stored true mesh, vertex to vertex, outer surface) and the **features** split into their
systematic part (mean over samples of recorded - twin per mic and bin) and random part, for the
default twin ("before"), the calibrated twin ("after") and the stand-in's true config ("floor"), on
the same compared samples; the raw cuts 1 - after / before with 95 % intervals from a bootstrap over
trajectories. Writes ``<run>/check.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import time
from pathlib import Path

import numpy as np

from poe.calibrate import CalibrateConfig, parameter_values, resolve_parameters
from poe.calibrate.check import reseeded, target_residuals, twin_residuals
from poe.calibrate.mechanics import per_sample_errors
from poe.calibrate.replay import replay, replay_config
from poe.calibrate.run import observations
from poe.config import config_from_dict, load_config
from poe.data import PoeDataset
from poe.sim.config import SimConfig


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--run", required=True)
    p.add_argument("--standin", required=True)
    p.add_argument("--data", required=True)
    p.add_argument("--n-resamples", type=int, default=1000, help="trajectory-bootstrap resamples of the cuts")
    p.add_argument("--no-target", action="store_true", help="skip the shape / feature residuals (two more replays)")
    p.add_argument("--floor-seed", type=int, default=None,
                   help="also the true config with its device stated and this seed (other excitation / noise draws)")
    args = p.parse_args()
    tic, cpu0, load0 = time.perf_counter(), _cpu(), os.getloadavg()
    res = json.loads((Path(args.run) / "results.json").read_text())
    cal = config_from_dict(CalibrateConfig, res["calibrate_config"])
    truth_cfg = load_config(SimConfig, args.standin)
    params = [q for q in resolve_parameters(cal.parameters, cal.bounds) if q.stage == "mechanics"]
    truth = parameter_values(truth_cfg, params)
    rows = []
    for q, t, row in zip(params, truth, res["parameters"]):
        err = row["estimate"] - t
        rows.append({"name": q.name, "true": float(t), "estimate": row["estimate"], "interval95": row["interval95"],
                     "error_rel_true": float(abs(err) / abs(t)) if t else None,
                     "error_rel_range": float(abs(err) / q.span), "identifiable": row["identifiable"]})
    with PoeDataset(args.data) as ds:
        obs, _ = observations(ds, cal.max_samples)
        oracle = dataclasses.replace(truth_cfg, finger=ds.finger.config)   # all true mechanics, tip cap included
        kw = {"tolerance": cal.replay_tolerance, "droop_iterations": cal.replay_droop_iterations}
        floor_rep = replay(replay_config(oracle, kw["tolerance"]), obs.readings, obs.runs,
                           droop_iterations=kw["droop_iterations"])
        surf = floor_rep["surface"]
        mask = obs.use.copy()
        mask[res["samples"]["outliers"]] = False
        target = None if args.no_target else _target(args, res, cal, ds, obs, mask, oracle, floor_rep, kw)
    e = per_sample_errors(obs, surf)
    floor = {"marker_rms_mm": float(np.sqrt(np.nanmean(e["marker"][mask] ** 2))),
             "cloud_to_surface_mm": float(np.nanmean(e["cloud"][mask]))}
    r = res["residuals"]
    share = {k: (r["before"][k] - r["after"][k]) / max(r["before"][k] - floor[k], 1e-12) for k in floor}
    out = {"parameters": rows, "floor_true_mechanics": floor, "before": r["before"], "after": r["after"],
           "removable_share_removed": share, "target_residuals": target,
           "timing": {"wall_s": time.perf_counter() - tic, "cpu_s": _cpu() - cpu0, "loadavg_start": load0,
                      "loadavg_end": os.getloadavg()}}
    (Path(args.run) / "check.json").write_text(json.dumps(out, indent=2))
    for row in rows:
        print(f"{row['name']:28s} true {row['true']:+.3f} est {row['estimate']:+.3f} "
              f"err/true {row['error_rel_true'] if row['error_rel_true'] is None else round(row['error_rel_true'], 3)} "
              f"err/range {row['error_rel_range']:.3f} identifiable {row['identifiable']}")
    for k in floor:
        print(f"{k}: before {r['before'][k]:.3f} after {r['after'][k]:.3f} floor {floor[k]:.3f} "
              f"removable share removed {100 * share[k]:.0f} %")
    if target is not None:
        _print_target(target)
    t = out["timing"]
    print(f"check: {t['wall_s']:.0f} s wall, {t['cpu_s']:.0f} s CPU, load average {t['loadavg_start'][0]:.1f} -> "
          f"{t['loadavg_end'][0]:.1f}")


def _cpu() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _target(args, res, cal, ds, obs, mask, oracle, floor_rep, kw) -> dict:
    """Shape and feature residuals of the default, calibrated and true twins (poe.calibrate.check)."""
    base = dataclasses.replace(load_config(SimConfig, cal.base), finger=ds.finger.config)
    calibrated = dataclasses.replace(load_config(SimConfig, Path(args.run) / res["calibrated_config"]),
                                     finger=ds.finger.config)
    band = {"fmin": cal.acoustics.fmin, "fmax": cal.acoustics.fmax}
    twins = {"before": twin_residuals(base, ds, obs, mask, **band, **kw),
             "after": twin_residuals(calibrated, ds, obs, mask, **band, **kw),
             "floor": twin_residuals(oracle, ds, obs, mask, **band, **kw, replayed=floor_rep)}
    if args.floor_seed is not None:      # the true replay reused: the same mechanics, other acoustic draws
        twins["floor_reseeded"] = twin_residuals(reseeded(oracle, ds.finger, args.floor_seed), ds, obs, mask,
                                                 **band, **kw, replayed=floor_rep)
    bins = twins["after"]["signal_bins"]          # the calibrated twin's signal-dominated bins, one mask for all
    out = target_residuals(twins, bins, n_resamples=args.n_resamples, seed=cal.seed)
    out["n_signal_bins_per_mic"] = [int(v) for v in bins.sum(axis=1)]
    out["n_bins_per_mic"] = int(bins.shape[1])
    return out


def _print_target(t: dict) -> None:
    for name in ("before", "after", "floor", "floor_reseeded"):
        if name in t:
            f = t[name]["features"]
            print(f"  {name:15s} shape {t[name]['shape']['mean_mm']:.4f} mm mean, {t[name]['shape']['rms_mm']:.4f} RMS; "
                  f"features systematic {f['systematic_db']:.3f} dB (debiased {f['systematic_debiased_db']:.3f}, "
                  f"noise of the mean {f['noise_in_systematic_db']:.3f}), random {f['random_db']:.3f} dB; "
                  f"systematic per mic {' / '.join(f'{v:.2f}' for v in f['systematic_per_mic'])} dB")
    print(f"target residuals on {t['before']['n_samples']} compared samples "
          f"({t['cuts']['shape_mean_mm']['n_clusters']} trajectories), signal bins per mic "
          f"{t['n_signal_bins_per_mic']} of {t['n_bins_per_mic']}:")
    for k, c in t["cuts"].items():
        lo, hi = c["ci95"] if c["ci95"] else (float("nan"), float("nan"))
        share = c.get("removable_share_removed")
        print(f"  {k:32s} before {c['before']:.4f} after {c['after']:.4f} floor {c.get('floor', float('nan')):.4f} "
              f"raw cut {100 * c['cut']:.1f} % [{100 * lo:.1f}, {100 * hi:.1f}]"
              + ("" if share is None else f", removable share removed {100 * share:.0f} %"))


if __name__ == "__main__":
    main()
