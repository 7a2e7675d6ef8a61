"""CPU and wall time of ``poe-calibrate`` (docs/calibration.md "Measured", the 30-min target).

Run from the repository root::

    python benchmarks/calibration_time.py --quick            # a 20-sample robot_a recording, max_nfev 2 (~2 min)
    python benchmarks/calibration_time.py --data robot_a.h5 workers=2          # the 300-sample target
    python benchmarks/calibration_time.py --data ra40.h5 optimiser.max_nfev=16  # any recording, any overrides

The overrides are ``configs/calibrate.yaml``'s (dotted). BLAS runs on one thread (threadpoolctl);
the replays are the FEM's, ``workers`` processes. Prints one JSON line: wall and CPU time (this
process and its replay workers), the load average before and after, the replays and replayed
samples, the CPU per replayed sample and step (the unit that scales to other recordings), the stages
(mechanics, the rest: before / after replays, acoustics, outputs) and a per-step profile of one
trajectory's replay (Newton iterations and CPU by position in the trajectory: the first sample
starts from rest). Written into ``<out>/timing.json`` too.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _cpu() -> float:
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _profile(data: Path, base_path: str) -> list[dict]:
    """Newton iterations and CPU per step of the first trajectory's replay at the base twin."""
    import dataclasses

    import numpy as np

    from poe.config import load_config
    from poe.data import PoeDataset
    from poe.sim.config import SimConfig
    from poe.sim.twin import FingerTwin

    from poe.calibrate.replay import trajectory_runs

    with PoeDataset(data) as ds:
        base = dataclasses.replace(load_config(SimConfig, str(ROOT / base_path)), finger=ds.finger.config)
        idx = trajectory_runs(ds.trajectory)[0]
        readings = np.asarray(ds.servo_positions, float)[idx]
    twin = FingerTwin(base)
    twin.reset()
    rng, rows = np.random.default_rng(0), []
    for k, r in enumerate(readings):
        load = np.array([twin.tensions[a] - twin.tensions[b] for a, b in twin.servo.servo_tendons])
        t = time.process_time()
        state = twin.step(r + base.servo.servo_compliance * load, rng)
        rows.append({"step": k, "iterations": int(state.result.iterations), "cpu_s": round(time.process_time() - t, 4)})
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", help="recording (format v1); --quick simulates one")
    p.add_argument("--config", default=str(ROOT / "configs/calibrate.yaml"))
    p.add_argument("--out", default=None, help="calibration output folder (default: a temporary one)")
    p.add_argument("--quick", action="store_true", help="20-sample robot_a recording, optimiser.max_nfev=2")
    p.add_argument("overrides", nargs="*")
    args = p.parse_args()
    sys.path.insert(0, str(ROOT / "src"))
    from threadpoolctl import threadpool_limits

    from poe.calibrate import CalibrateConfig, calibrate
    from poe.config import load_config

    tmp = Path(tempfile.mkdtemp(prefix="poe_caltime_"))
    data = Path(args.data) if args.data else None
    overrides = list(args.overrides)
    if args.quick:
        data = tmp / "ra20.h5"
        subprocess.run([sys.executable, "-m", "poe.cli.simulate", "--config", str(ROOT / "configs/sim/robot_a.yaml"),
                        "n_samples=20", "trajectory.samples_per_trajectory=10", "camera.n_points=800", "--workers", "1",
                        "--no-progress", "--out", str(data)], check=True, env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
        overrides = ["optimiser.max_nfev=2", "bootstrap=20", *overrides]
    if data is None:
        p.error("--data or --quick")
    cfg = load_config(CalibrateConfig, args.config, overrides)
    cfg.base = str(ROOT / cfg.base) if not Path(cfg.base).is_absolute() else cfg.base
    out = Path(args.out) if args.out else tmp / "calibration"
    load0, w0, c0 = os.getloadavg(), time.perf_counter(), _cpu()
    with threadpool_limits(1):
        res = calibrate(cfg, data, out, progress=False)
        profile = _profile(data, "configs/sim/default.yaml")
    wall, cpu = time.perf_counter() - w0, _cpu() - c0
    s, t = res["samples"], res["timing"]
    n_rep = res.get("mechanics", {}).get("n_replays", 0)
    steps = n_rep * s["n_replayed"]
    row = {"data": str(data), "overrides": overrides, "workers": cfg.workers, "wall_s": round(wall, 1),
           "cpu_s": round(cpu, 1), "load_before": round(load0[0], 2), "load_after": round(os.getloadavg()[0], 2),
           "n_replays": n_rep, "n_replayed_samples": s["n_replayed"], "n_compared": s["n_compared"],
           "mechanics_wall_s": round(t["mechanics_s"], 1), "mechanics_cpu_s": round(t.get("mechanics_cpu_s", 0), 1),
           "rest_cpu_s": round(t.get("total_cpu_s", 0) - t.get("mechanics_cpu_s", 0), 1),
           "cpu_per_replayed_sample_step_s": round(t.get("mechanics_cpu_s", 0) / max(steps, 1), 4),
           "profile_first_trajectory": profile}
    out.mkdir(parents=True, exist_ok=True)
    (out / "timing.json").write_text(json.dumps(row, indent=2))
    print(json.dumps(row))


if __name__ == "__main__":
    main()
