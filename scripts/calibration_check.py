"""Score a poe-calibrate run against the stand-in it calibrated (evaluation only: reads the stand-in's config).

    python scripts/calibration_check.py --run runs/calib_a --standin configs/sim/robot_a.yaml --data robot_a.h5

Prints, per fitted parameter, the error against the stand-in's true value (relative to the true
value, and to the bound range) and the residual floor: the marker RMS / cloud-to-surface distance
of the twin with the stand-in's *true* mechanics (its whole config, physics outside the calibrated
family included) on the same compared samples, so that the share of
the *removable* residual that the calibration removed, (before - after) / (before - floor), can be
read beside the raw reduction. Writes ``<run>/check.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from poe.calibrate import CalibrateConfig, parameter_values, resolve_parameters
from poe.calibrate.mechanics import per_sample_errors
from poe.calibrate.replay import replay
from poe.calibrate.run import observations
from poe.config import config_from_dict, load_config
from poe.data import PoeDataset
from poe.sim.config import SimConfig


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--run", required=True)
    p.add_argument("--standin", required=True)
    p.add_argument("--data", required=True)
    args = p.parse_args()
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
        import dataclasses

        oracle = dataclasses.replace(truth_cfg, finger=ds.finger.config)   # all true mechanics, tip cap included
        surf = replay(oracle, obs.readings, obs.runs)["surface"]
    mask = obs.use.copy()
    mask[res["samples"]["outliers"]] = False
    e = per_sample_errors(obs, surf)
    floor = {"marker_rms_mm": float(np.sqrt(np.nanmean(e["marker"][mask] ** 2))),
             "cloud_to_surface_mm": float(np.nanmean(e["cloud"][mask]))}
    r = res["residuals"]
    share = {k: (r["before"][k] - r["after"][k]) / max(r["before"][k] - floor[k], 1e-12) for k in floor}
    out = {"parameters": rows, "floor_true_mechanics": floor, "before": r["before"], "after": r["after"],
           "removable_share_removed": share}
    (Path(args.run) / "check.json").write_text(json.dumps(out, indent=2))
    for row in rows:
        print(f"{row['name']:28s} true {row['true']:+.3f} est {row['estimate']:+.3f} "
              f"err/true {row['error_rel_true'] if row['error_rel_true'] is None else round(row['error_rel_true'], 3)} "
              f"err/range {row['error_rel_range']:.3f} identifiable {row['identifiable']}")
    for k in floor:
        print(f"{k}: before {r['before'][k]:.3f} after {r['after'][k]:.3f} floor {floor[k]:.3f} "
              f"removable share removed {100 * share[k]:.0f} %")


if __name__ == "__main__":
    main()
