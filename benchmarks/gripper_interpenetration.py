"""How often and how deep the gripper twin's fingers pass through each other (docs/gripper.md):
poe.sim.finger_contact on a simulated gripper dataset's meshes; with --simulate, the same gripper
simulated with finger-finger contact off (the default twin) and on (finger_contact.enabled), one
process, one BLAS thread, its CPU seconds per sample next to the depths.

    PYTHONPATH=src python benchmarks/gripper_interpenetration.py --data data/sim/gripper-<hash> [--samples 300]
    PYTHONPATH=src python benchmarks/gripper_interpenetration.py --simulate 200     # off vs on, 200 samples
    PYTHONPATH=src python benchmarks/gripper_interpenetration.py --quick            # --simulate 50 (~2-3 min idle)
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def report(data: Path, samples: int) -> dict:
    from poe.data.gripper import GripperDataset
    from poe.sim.finger_contact import gripper_depths, summarise_depths

    with GripperDataset(data) as g:
        idx = np.arange(len(g)) if samples <= 0 else np.linspace(0, len(g) - 1, min(samples, len(g))).astype(int)
        c0 = time.process_time()
        D = gripper_depths(g, idx)
        has_obj = np.isfinite(g.objects[idx, 0])
    out = {"data": str(data), **summarise_depths(D), "cpu_s": round(time.process_time() - c0, 1),
           "loadavg": list(os.getloadavg())}
    for name, m in (("with_object", has_obj), ("without_object", ~has_obj)):
        out[name] = summarise_depths(D[m])
    N = D.shape[1]
    out["pairs_fraction_over_0mm"] = {f"{i}-{j}": float(np.mean(np.maximum(D[:, i, j], D[:, j, i]) > 0))
                                      for i in range(N) for j in range(i + 1, N)}
    return out


def simulate_both(n: int, overrides: list[str]) -> dict:
    """The default 3-finger gripper (configs/sim/gripper.yaml) of ``n`` samples, contact off and on."""
    from threadpoolctl import threadpool_limits

    from poe.config import load_config
    from poe.sim.gripper import GripperSimConfig
    from poe.sim.gripper_generate import simulate_gripper

    out = {"n_samples": n, "overrides": overrides}
    with tempfile.TemporaryDirectory() as tmp, threadpool_limits(1):
        for name, on in (("off", "false"), ("on", "true")):
            cfg = load_config(GripperSimConfig, REPO / "configs/sim/gripper.yaml",
                              [f"sim.n_samples={n}", "grasp.report_interpenetration=true",
                               f"finger_contact.enabled={on}", *overrides])
            c0, w0, l0 = time.process_time(), time.perf_counter(), os.getloadavg()[0]
            d = simulate_gripper(cfg, Path(tmp) / name, workers=1, progress=False)
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
            out[name] = {"sim_cpu_s": round(cpu, 1), "sim_wall_s": round(wall, 1),
                         "sim_cpu_s_per_sample": round(cpu / n, 3), "loadavg_1min": [l0, os.getloadavg()[0]],
                         **report(d, 0)}
            if on == "true":
                fc = np.load(d / "grasp.npz")["finger_contact"]
                out[name]["samples_with_finger_force"] = float(np.mean(fc[:, :, 0].max(axis=1) > 0))
    out["cpu_ratio_on_off"] = round(out["on"]["sim_cpu_s"] / out["off"]["sim_cpu_s"], 3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data")
    ap.add_argument("--samples", type=int, default=0, help="evenly spaced samples (0: all)")
    ap.add_argument("--simulate", type=int, default=0, help="simulate this many samples, contact off and on")
    ap.add_argument("--quick", action="store_true", help="--simulate 50")
    ap.add_argument("overrides", nargs="*", help="dotted GripperSimConfig overrides for --simulate")
    args = ap.parse_args()
    if args.quick or args.simulate:
        print(json.dumps(simulate_both(args.simulate or 50, args.overrides), indent=1))
        return
    if not args.data:
        ap.error("--data (or --quick)")
    print(json.dumps(report(Path(args.data), args.samples), indent=1))


if __name__ == "__main__":
    main()
