"""How often and how deep the gripper twin's fingers pass through each other (finger-finger contact
is not modelled; docs/gripper.md): poe.sim.finger_contact on a simulated gripper dataset's meshes.

    PYTHONPATH=src python benchmarks/gripper_interpenetration.py --data data/sim/gripper-<hash> [--samples 300]
    PYTHONPATH=src python benchmarks/gripper_interpenetration.py --quick     # a tiny gripper (~1 min)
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data")
    ap.add_argument("--samples", type=int, default=0, help="evenly spaced samples (0: all)")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    if args.quick:
        from poe.config import load_config
        from poe.sim.gripper import GripperSimConfig
        from poe.sim.gripper_generate import simulate_gripper

        with tempfile.TemporaryDirectory() as tmp:
            cfg = load_config(GripperSimConfig, REPO / "configs/sim/gripper_tiny.yaml", ["grasp.probability=1.0"])
            print(json.dumps(report(simulate_gripper(cfg, Path(tmp) / "g", progress=False), 0), indent=1))
        return
    if not args.data:
        ap.error("--data (or --quick)")
    print(json.dumps(report(Path(args.data), args.samples), indent=1))


if __name__ == "__main__":
    main()
