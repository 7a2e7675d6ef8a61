"""Coverage of poe-calibrate's 95 % intervals on the twin (docs/calibration.md "Identifiability and intervals").

Repeats the mechanical calibration on several small robot_a-like recordings (robot_a's true
parameters, other seeds: other trajectories and noise) and counts how often each interval method
covers the truth::

    python benchmarks/calibration_coverage.py --quick                       # 2 seeds x 20 samples (~3 min)
    python benchmarks/calibration_coverage.py --seeds 201-210 --out /tmp/cov # 10 x 40 samples (~30 min CPU)
    python benchmarks/calibration_coverage.py --summarise /tmp/cov           # the table from saved fits only

Per seed it simulates ``configs/sim/robot_a.yaml seed=<s> n_samples=<n>`` (if the file is missing),
fits the mechanics (``fit_mechanics``, the config's optimiser settings but ``max_nfev``), saves the
fit (``fit_<s>.npz``: scaled estimate, loss-weighted Jacobian and residual, trajectory and sample of
each row, the truth) and its CPU time. The summary computes every method of
:func:`poe.calibrate.mechanics.interval_methods` from the saved fits (no replays) and prints, per
method, the number of (seed, parameter) intervals covering the truth with a 95 % Clopper-Pearson
interval on the coverage (the 7 parameters of one seed are not independent: read it as rough).
Evaluation only: it reads the stand-in's config for the truth, which ``poe-calibrate`` never does.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def _simulate(seed: int, n: int, spt: int, path: Path) -> None:
    if path.exists():
        return
    cmd = [sys.executable, "-m", "poe.cli.simulate", "--config", str(ROOT / "configs/sim/robot_a.yaml"), f"seed={seed}",
           f"n_samples={n}", f"trajectory.samples_per_trajectory={spt}", "camera.n_points=800", "--workers", "1",
           "--no-progress", "--out", str(path)]
    subprocess.run(cmd, check=True, env={**os.environ, "PYTHONPATH": str(ROOT / "src")})


def _fit(path: Path, out: Path, seed: int, max_nfev: int, droop_iterations: int = 0) -> dict:
    from poe.calibrate import CalibrateConfig, parameter_values, resolve_parameters
    from poe.calibrate.mechanics import fit_mechanics
    from poe.calibrate.run import observations
    from poe.config import load_config
    from poe.data import PoeDataset
    from poe.sim.config import SimConfig

    cal = load_config(CalibrateConfig, str(ROOT / "configs/calibrate.yaml"))
    base = load_config(SimConfig, str(ROOT / cal.base))
    truth_cfg = load_config(SimConfig, str(ROOT / "configs/sim/robot_a.yaml"))
    params = [q for q in resolve_parameters(cal.parameters, cal.bounds) if q.stage == "mechanics"]
    with PoeDataset(path) as ds:
        base = dataclasses.replace(base, finger=ds.finger.config)
        obs, left = observations(ds)
    oc = cal.optimiser
    c0, k0 = time.process_time(), _children_cpu()
    fit = fit_mechanics(base, params, parameter_values(base, params), obs, marker_sigma=oc.marker_sigma,
                        cloud_sigma=oc.cloud_sigma, max_nfev=max_nfev, diff_step=oc.diff_step, loss=oc.loss,
                        f_scale=oc.f_scale, xtol=oc.xtol, ftol=oc.ftol, droop_iterations=droop_iterations)
    cpu = time.process_time() - c0 + _children_cpu() - k0
    lo = np.array([q.bounds[0] for q in params])
    span = np.array([q.span for q in params])
    truth = (parameter_values(truth_cfg, params) - lo) / span
    sample = np.repeat(np.flatnonzero(obs.use), 22)
    np.savez(out / f"fit_{seed}.npz", u=fit.u, jacobian=fit.jacobian, residual=fit.residual,
             trajectory=obs.trajectory[sample], sample=sample, truth=truth, lo=lo, span=span,
             names=np.array([q.name for q in params]))
    return {"seed": seed, "n_compared": left["n_compared"], "n_trajectories": left["n_trajectories"],
            "n_replays": fit.n_replays, "cpu_s": cpu, "message": fit.message}


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    from scipy.stats import beta

    a = (1 - level) / 2
    lo = 0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a, k + 1, n - k))
    return lo, hi


def _cov(z) -> np.ndarray:
    J, r = z["jacobian"], z["residual"]
    return float(r @ r) / (len(r) - J.shape[1]) * np.linalg.pinv(J.T @ J)


def summarise(out: Path) -> dict:
    from poe.calibrate.mechanics import interval_methods, scaled_intervals

    fits = sorted(out.glob("fit_*.npz"))
    if not fits:
        raise SystemExit(f"no fit_*.npz in {out}")
    table: dict[str, dict] = {}
    errors, steps = [], []
    for f in fits:
        z = np.load(f)
        errors.append((z["u"] - z["truth"]).tolist())
        J, r = z["jacobian"], z["residual"]
        steps.append(np.abs(np.linalg.pinv(J.T @ J) @ (J.T @ r)).tolist())   # the Gauss-Newton step left at the stop
        for method in interval_methods():
            for cluster in ("trajectory", "sample"):
                if method in ("fisher",) and cluster == "sample":
                    continue
                key = method if method == "fisher" else f"{method}/{cluster}"
                iv = scaled_intervals(z["u"], z["jacobian"], z["residual"], z[cluster], method=method)
                cover = (iv[:, 0] <= z["truth"]) & (z["truth"] <= iv[:, 1])
                row = table.setdefault(key, {"covered": 0, "n": 0, "half_width": [], "per_parameter": 0})
                row["covered"] += int(cover.sum())
                row["n"] += len(cover)
                row["half_width"].append(float(np.mean((iv[:, 1] - iv[:, 0]) / 2)))
                row["per_parameter"] = (np.asarray(row["per_parameter"]) + cover.astype(int)).tolist()
        # the code before the interval work: percentile bootstrap, residual weighted by (1 + z)^-1/4 instead of
        # scipy's (1 + z)^+1/4 (soft_l1, f_scale 3): the old rows of docs/calibration.md
        f = z["residual"].copy()
        for _ in range(50):
            f = z["residual"] / (1 + (f / 3.0) ** 2) ** 0.25
        old = f * (1 + (f / 3.0) ** 2) ** -0.25
        iv = scaled_intervals(z["u"], z["jacobian"], old, z["trajectory"], method="bootstrap")
        cover = (iv[:, 0] <= z["truth"]) & (z["truth"] <= iv[:, 1])
        row = table.setdefault("bootstrap/trajectory, old weights", {"covered": 0, "n": 0, "half_width": [],
                                                                     "per_parameter": 0})
        row["covered"] += int(cover.sum())
        row["n"] += len(cover)
        row["half_width"].append(float(np.mean((iv[:, 1] - iv[:, 0]) / 2)))
        row["per_parameter"] = (np.asarray(row["per_parameter"]) + cover.astype(int)).tolist()
    names = [str(s) for s in np.load(fits[0])["names"]]
    print(f"{len(fits)} fits; error / bound range (mean, sd over seeds) per parameter:")
    e = np.asarray(errors)
    for k, name in enumerate(names):
        print(f"  {name:28s} mean {e[:, k].mean():+.4f}  sd {e[:, k].std(ddof=1) if len(e) > 1 else 0:.4f}")
    print(f"  Gauss-Newton step left at the stop (share of range): mean {np.mean(steps):.4f}, max {np.max(steps):.4f}")
    z_all = np.asarray(errors) / np.asarray([[np.sqrt(np.diag(_cov(np.load(f))))[k] for k in range(len(names))]
                                             for f in fits])
    print(f"  error / Fisher sd over all (seed, parameter): rms {np.sqrt(np.mean(z_all ** 2)):.2f} (1 if calibrated)")
    print("| method / cluster | covered | coverage [95 % CP] | mean half-width (share of range) | per parameter |")
    print("|---|---|---|---|---|")
    for key, row in table.items():
        lo, hi = clopper_pearson(row["covered"], row["n"])
        row["coverage"] = row["covered"] / row["n"]
        row["coverage_ci"] = [lo, hi]
        row["mean_half_width"] = float(np.mean(row.pop("half_width")))
        print(f"| {key} | {row['covered']}/{row['n']} | {row['coverage']:.2f} [{lo:.2f}, {hi:.2f}] | "
              f"{row['mean_half_width']:.4f} | {row['per_parameter']} |")
    res = {"fits": [f.name for f in fits], "parameters": names, "errors_scaled": errors, "gn_step_left": steps,
           "error_over_fisher_sd_rms": float(np.sqrt(np.mean(z_all ** 2))), "methods": table}
    (out / "coverage.json").write_text(json.dumps(res, indent=2))
    return res


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="201-210")
    p.add_argument("--n-samples", type=int, default=40)
    p.add_argument("--samples-per-trajectory", type=int, default=10)
    p.add_argument("--max-nfev", type=int, default=8)
    p.add_argument("--out", default="/tmp/poe_coverage")
    p.add_argument("--quick", action="store_true", help="2 seeds x 20 samples, max_nfev 3")
    p.add_argument("--droop-iterations", type=int, default=0, help="replay_droop_iterations of the fits")
    p.add_argument("--recordings", help="folder of existing ra_<seed>.h5 (default: --out)")
    p.add_argument("--summarise", metavar="DIR", help="only the table, from the fits saved in DIR")
    args = p.parse_args()
    sys.path.insert(0, str(ROOT / "src"))
    if args.summarise:
        summarise(Path(args.summarise))
        return
    if args.quick:
        args.seeds, args.n_samples, args.samples_per_trajectory, args.max_nfev = "201,202", 20, 5, 3
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    load0, w0 = os.getloadavg(), time.perf_counter()
    runs = []
    for seed in _seeds(args.seeds):
        data = Path(args.recordings or out) / f"ra_{seed}.h5"
        _simulate(seed, args.n_samples, args.samples_per_trajectory, data)
        if not (out / f"fit_{seed}.npz").exists():
            runs.append(_fit(data, out, seed, args.max_nfev, args.droop_iterations))
            print(json.dumps(runs[-1]), flush=True)
    summarise(out)
    print(f"wall {time.perf_counter() - w0:.0f} s, load average {load0[0]:.2f} -> {os.getloadavg()[0]:.2f}; "
          f"fits: {json.dumps(runs)}")


if __name__ == "__main__":
    main()
