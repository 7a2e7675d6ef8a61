"""Wall and CPU time of the transfer grid (``task: transfer``, docs/calibration.md "Transfer").

Run from the repository root::

    python benchmarks/transfer.py --quick                 # a tiny grid on synthetic data (< 1 min)
    python benchmarks/transfer.py --config configs/transfer_small.yaml        # the reduced grid (~20 min loaded)
    python benchmarks/transfer.py --config configs/transfer.yaml transfer.workers=2   # the full grid

Prints wall time, CPU time of this process and its children (``resource.getrusage``), the load
average before and after, and per run of the grid its training and total wall time (from the
experiment's ``results.json``). The experiment's own cached datasets (``data/sim``) and finished
model runs are reused, as ``poe-eval`` does: pass a fresh ``out_dir=`` to time the training again.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import yaml


def _quick_config(tmp: Path) -> Path:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.models.conftest import make_learnable_dataset

    files = {}
    for name, seed in (("robot", 0), ("twin", 1), ("calibrated", 2)):
        files[name] = tmp / f"{name}.h5"
        make_learnable_dataset(files[name], n=90, seed=seed)
    fast = ["train.epochs=3", "train.patience=3", "poem.eval_anchors=2", "poem.anchor_iters=5", "poem.max_iters=3",
            "poem.surface_points=400"]
    cfg = {"task": "transfer", "name": "bench", "out_dir": str(tmp / "runs"),
           "transfer": {"standins": [{"name": "robot", "path": str(files["robot"]),
                                      "calibrated_config": "configs/sim/tiny.yaml",
                                      "calibrated_data": str(files["calibrated"])}],
                        "robot_samples": 90, "n_test": 20, "n_values": [20, 40],
                        "twins": [{"name": "default", "path": str(files["twin"])}], "calibration": {"max_samples": 10},
                        "train_overrides": fast, "n_points": 400, "bootstrap_resamples": 500, "workers": 1}}
    path = tmp / "bench.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def _cpu() -> float:
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default=None, help="a transfer experiment config (default with --quick: a tiny one)")
    p.add_argument("--quick", action="store_true", help="a tiny grid on synthetic data")
    p.add_argument("overrides", nargs="*")
    args = p.parse_args(argv)
    from poe.experiments.registry import load_experiment
    from poe.experiments.runner import run

    with tempfile.TemporaryDirectory() as tmp:
        path = _quick_config(Path(tmp)) if args.quick or not args.config else Path(args.config)
        cfg = load_experiment(path, args.overrides)
        load0, wall0, cpu0 = os.getloadavg(), time.perf_counter(), _cpu()
        results, out = run(cfg, progress=False)
        wall, cpu, load1 = time.perf_counter() - wall0, _cpu() - cpu0, os.getloadavg()
    print(f"transfer grid {path}: wall {wall:.1f} s, CPU {cpu:.1f} s (self + children), "
          f"load average {load0[0]:.1f} -> {load1[0]:.1f}, {os.cpu_count()} CPUs")
    print(json.dumps(results.get("timing", {})))
    for r in results["rows"]:
        print(f"  {r['standin']:10s} {r['start']:12s} N={str(r['n']):5s} mean {r['mean']:.2f} mm  "
              f"train wall {r['train_wall_s']:.1f} s  total {r['wall_s']:.1f} s{'  (reused)' if r['reused'] else ''}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
