"""Cost of ``init.select: cv`` against ``init.select: split`` for one POE-M fine-tuning.

Run from the repository root::

    python benchmarks/finetune_select.py --quick        # synthetic data (150 samples, 5 trajectories), < 1 min
    python benchmarks/finetune_select.py --data robot.h5 --source runs/<twin run> --n 100 1000

Per N (the first N samples of ``--data`` train; the rest are not read): wall and CPU time
(``time.process_time``, one BLAS thread via threadpoolctl, one torch thread) of the fine-tuning with
each selection, their ratio, the choice (lr, epochs) and the load average before and after.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path


def _quick(tmp: Path) -> tuple[Path, Path, list[int], list[str]]:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.models.conftest import make_learnable_dataset

    from poe.data import PoeDataset
    from poe.models.run import train_run

    make_learnable_dataset(tmp / "robot.h5", n=150, seed=0)     # trajectories of 30
    make_learnable_dataset(tmp / "twin.h5", n=90, seed=1)
    fast = ["train.epochs=40", "train.patience=10", "poem.eval_anchors=2", "poem.anchor_iters=5",
            "train.val_chamfer=false", "train.progress=false"]
    from poe.config import load_config
    from poe.models import RunConfig

    with PoeDataset(tmp / "twin.h5") as ds:
        train_run(load_config(RunConfig, "configs/poem.yaml", fast), ds, tmp / "src")
    return tmp / "robot.h5", tmp / "src", [60, 150], fast


def _time_one(data: Path, source: Path, n: int, overrides: list[str], select: str) -> dict:
    import numpy as np
    import torch
    from threadpoolctl import threadpool_limits

    from poe.config import load_config
    from poe.data import PoeDataset
    from poe.models import RunConfig
    from poe.models.run import train_run

    cfg = load_config(RunConfig, "configs/poem.yaml", [*overrides, f"init.from_run={source}", f"init.select={select}",
                                                       "train.threads=1", "train.progress=false"])
    with PoeDataset(data) as ds, threadpool_limits(1):
        ds.split = {"train": np.arange(n), "test": np.arange(n, len(ds))}
        torch.set_num_threads(1)
        w0, c0 = time.perf_counter(), time.process_time()
        _, summary = train_run(cfg, ds)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    cv = summary.get("cv", {})
    return {"wall_s": wall, "cpu_s": cpu, "lr": cv.get("lr", cfg.train.lr),
            "epochs": cv.get("epochs", summary.get("best_epoch"))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--data", type=Path)
    p.add_argument("--source", type=Path)
    p.add_argument("--n", type=int, nargs="+", default=[100, 1000])
    p.add_argument("overrides", nargs="*", help="run config overrides (configs/poem.yaml)")
    a = p.parse_args(argv)
    if not a.quick and (a.data is None or a.source is None):
        p.error("expected --quick, or --data and --source")
    print(f"load average before: {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as tmp:
        data, source, ns, overrides = _quick(Path(tmp)) if a.quick else (a.data, a.source, a.n, a.overrides)
        for n in ns:
            split = _time_one(data, source, n, overrides, "split")
            cv = _time_one(data, source, n, overrides, "cv")
            print(f"N={n}: split {split['wall_s']:.1f} s wall / {split['cpu_s']:.1f} s CPU (epoch {split['epochs']}); "
                  f"cv {cv['wall_s']:.1f} s wall / {cv['cpu_s']:.1f} s CPU (lr {cv['lr']:.3g}, {cv['epochs']} epochs); "
                  f"CPU ratio cv / split {cv['cpu_s'] / max(split['cpu_s'], 1e-9):.1f}")
    print(f"load average after: {os.getloadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
