"""The acoustic calibration stage alone, at a recording's stored true shapes (no FEM): fit and time it.

    python benchmarks/calibrate_acoustics.py --data rb40.h5 --standin configs/sim/robot_b.yaml
    python benchmarks/calibrate_acoustics.py --data rb40.h5 --quick        # mic heights only, 12 samples
    python benchmarks/calibrate_acoustics.py --data rb40.h5 --acoustic-change --sets full   # known acoustic changes

Makes the recording if ``--data`` does not exist (``poe-simulate`` of ``--standin`` with 40
samples, 10 per trajectory, 800 cloud points). Runs the closed-form fit alone (per-mic gain and
ripple, today's stage 3) and then each parameter set of ``--sets`` (default: the mic heights; the mic
heights with duct / wall loss, structure level, temperature and the speaker response), on the
contact-free samples' stored meshes and tendon tensions (the true shapes: the acoustic stage
isolated from the mechanics). Prints per mic the RMS residual (dB) and the estimates; with
``--standin`` (evaluation only) the true values beside them. CPU time (one BLAS thread) next to the
wall time and the load average; writes ``--out`` (JSON).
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

MICS = "acoustics.mic_height_offset"
#: --acoustic-change: the stand-in's acoustics changed within the bounds (mic 5 too, losses, level, temperature, speaker)
ACOUSTIC_CHANGE = {"mic_height_offset": (0.0, 0.0, 4.0, 0.0, -2.0, 0.0), "duct_loss": 1.6, "wall_loss": 0.12,
                   "structure_level": 0.4, "temperature": 25.0, "speaker_response_db": (1.0, -0.5, 0.5, 0.3, -0.3, 0.2)}
FULL = [MICS, "acoustics.duct_loss", "acoustics.wall_loss", "acoustics.structure_level", "acoustics.temperature",
        "acoustics.speaker_response_db"]


def _cpu() -> float:
    r, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime + c.ru_utime + c.ru_stime


def _make(path: Path, standin: str) -> None:
    cmd = [sys.executable, "-m", "poe.cli.simulate", "--config", standin, "n_samples=40",
           "trajectory.samples_per_trajectory=10", "camera.n_points=800", "--workers", "1", "--out", str(path),
           "--no-progress"]
    subprocess.run(cmd, check=True)


def _run(names, ds, base, idx, n_nonlinear, max_nfev):
    from poe.calibrate import resolve_parameters
    from poe.calibrate.acoustic_fit import fit_acoustics_at
    from poe.calibrate.acoustics import band_frequencies, recorded_spectra
    from poe.calibrate.config import AcousticFitConfig
    from poe.sim.acoustics import AcousticModel

    fc = AcousticFitConfig(nonlinear_samples=n_nonlinear, max_nfev=max_nfev)
    freqs = band_frequencies(ds.sr, fc.fmin, fc.fmax)
    rec = recorded_spectra(ds, idx, fc.fmin, fc.fmax)
    surf = np.stack([ds.mesh_vertices(int(i)) for i in idx]).astype(np.float64)
    args = (ds.finger, surf, np.asarray(ds.trajectory)[idx], np.asarray(ds.tendon_tension)[idx], ds.n_clip,
            fc.fmin, fc.fmax)
    params = [p for p in resolve_parameters(names) if p.stage == "acoustics"] if names else []
    w, c = time.perf_counter(), _cpu()
    prior = AcousticModel(ds.finger, base.acoustics, seed=base.seed)
    out = fit_acoustics_at(fc, base, params, rec, args, freqs, prior=prior)
    out["wall_s"], out["cpu_s"] = time.perf_counter() - w, _cpu() - c
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="/tmp/rb40.h5")
    ap.add_argument("--standin", default="configs/sim/robot_b.yaml")
    ap.add_argument("--base", default="configs/sim/default.yaml")
    ap.add_argument("--nonlinear-samples", type=int, default=40)
    ap.add_argument("--max-nfev", type=int, default=30)
    ap.add_argument("--sets", default="mics,full", help="comma list of: mics, full")
    ap.add_argument("--quick", action="store_true", help="mic heights only, on 12 samples (about a minute)")
    ap.add_argument("--acoustic-change", action="store_true",
                    help="fit a copy of --data re-synthesised (no FEM) with the stand-in's acoustics changed by "
                         "ACOUSTIC_CHANGE: an acoustic in-family check with known values")
    ap.add_argument("--out", default="calibrate_acoustics.json")
    a = ap.parse_args()
    from threadpoolctl import threadpool_limits

    from poe.calibrate.acoustic_fit import acoustic_values
    from poe.config import load_config
    from poe.data import PoeDataset
    from poe.sim.config import SimConfig

    data = Path(a.data)
    if not data.is_file():
        _make(data, a.standin)
    if a.acoustic_change:
        from poe.sim.resynthesize import resynthesize

        base_truth = load_config(SimConfig, a.standin)
        changed = dataclasses.replace(base_truth.acoustics, **ACOUSTIC_CHANGE)
        data = resynthesize(data, changed, data.with_name(data.stem + "_acoustic.h5"), overwrite=True)
    sets = {"mics": [MICS], "full": FULL}
    chosen = ["mics"] if a.quick else a.sets.split(",")
    n_nl = 12 if a.quick else a.nonlinear_samples
    report = {"load_before": os.getloadavg(), "data": str(data)}
    with threadpool_limits(1), PoeDataset(data) as ds:
        base = dataclasses.replace(load_config(SimConfig, a.base), finger=ds.finger.config)
        idx = np.flatnonzero(~np.asarray(ds.contact, bool))
        truth = load_config(SimConfig, a.standin) if a.standin else None
        if a.acoustic_change:
            truth = dataclasses.replace(truth, acoustics=dataclasses.replace(truth.acoustics, **ACOUSTIC_CHANGE))
            report["acoustic_change"] = ACOUSTIC_CHANGE
        for label, names in [("closed form only", [])] + [(s, sets[s]) for s in chosen]:
            r = _run(names, ds, base, idx, n_nl, a.max_nfev)
            row = {"rms_after": r["rms_after"].round(3).tolist(), "rms_before": r["rms_before"].round(3).tolist(),
                   "gain": r["gain"].round(3).tolist(), "wall_s": r["wall_s"], "cpu_s": r["cpu_s"]}
            print(f"\n== {label}: {len(idx)} samples, wall {r['wall_s']:.1f} s, CPU {r['cpu_s']:.1f} s")
            print("  RMS residual per mic (dB):", " ".join(f"{v:.2f}" for v in r["rms_after"]))
            nl = r["nonlinear"]
            if nl is not None:
                t = acoustic_values(truth, nl["params"]) if truth else [np.nan] * len(nl["params"])
                hw = np.array(nl["identifiability"]["sd_scaled"]) * 1.96
                hk = np.array(nl["identifiability_known_device"]["sd_scaled"]) * 1.96
                hs = np.array(nl["identifiability"]["sd_sandwich_scaled"]) * 1.96
                row["nonlinear"] = []
                for k, p in enumerate(nl["params"]):
                    print(f"  {p.name:34s} est {nl['estimate'][k]:+8.3f}  true {t[k]:+8.3f}  95% half-width "
                          f"{hw[k] * p.span:.3f} (device known {hk[k] * p.span:.3f}, robust {hs[k] * p.span:.3f})  identifiable "
                          f"{nl['identifiability']['identifiable'][k]}")
                    row["nonlinear"].append({"name": p.name, "estimate": float(nl["estimate"][k]), "true": float(t[k]),
                                             "halfwidth95": float(hw[k] * p.span),
                                             "halfwidth95_known_device": float(hk[k] * p.span),
                                             "halfwidth95_sandwich": float(hs[k] * p.span),
                                             "identifiable": bool(nl["identifiability"]["identifiable"][k])})
                row["n_renders"], row["rank"] = nl["n_renders"], nl["identifiability"]["rank"]
                print(f"  {nl['n_renders']} renders of {nl['n_samples']} samples; rank {row['rank']} of {len(nl['params'])}")
            if r.get("speaker") is not None:
                row["speaker"] = r["speaker"].round(3).tolist()
                print("  speaker response coefficients:", " ".join(f"{v:+.2f}" for v in r["speaker"]))
                if r.get("speaker_sd_joint") is not None:
                    row["speaker_halfwidth95_joint"] = (1.96 * r["speaker_sd_joint"]).round(3).tolist()
                    row["speaker_identifiable"] = r["speaker_identifiable"]
                    print("  95% half-widths, joint with the nonlinear parameters:",
                          " ".join(f"{v:.2f}" for v in row["speaker_halfwidth95_joint"]),
                          "identifiable", r["speaker_identifiable"])
            report[label] = row
    report["load_after"] = os.getloadavg()
    print(f"\nload average {report['load_before'][0]:.2f} -> {report['load_after'][0]:.2f}")
    Path(a.out).write_text(json.dumps(report, indent=2, default=float))


if __name__ == "__main__":
    main()
