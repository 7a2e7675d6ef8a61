"""Does microphone dropout cost POE-M accuracy with all microphones? A paired comparison.

Trains POE-M without dropout (``poem.mic_dropout=0``, otherwise ``configs/poem.yaml``) on the
dataset of a Table I run, scores it like Table I's POE-M row (the same test samples, the same
number of points), and compares with that row (trained with the default dropout) by a paired
bootstrap of the mean and of the worst-5 % mean. ::

    python benchmarks/mic_dropout_cost.py --table runs/table1 --data data/sim/default-<hash>.h5
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--table", default="runs/table1", help="a finished Table I run (results.json)")
    p.add_argument("--data", required=True)
    p.add_argument("--row", default="POE-M")
    args = p.parse_args(argv)

    from poe.config import load_config
    from poe.data import PoeDataset
    from poe.eval import paired_bootstrap, unidirectional_chamfer, verdict
    from poe.models import RunConfig
    from poe.models.train import train_run

    res = json.loads((Path(args.table) / "results.json").read_text())
    with_dropout = np.asarray(res["per_sample"][args.row])
    test = np.asarray(res["test_indices"])
    n_points = res.get("n_points") or 6000
    cfg = load_config(RunConfig, "configs/poem.yaml", ["poem.mic_dropout=0", "train.progress=false",
                                                       "name=poem_no_dropout"])
    with PoeDataset(args.data) as ds, tempfile.TemporaryDirectory() as tmp:
        model, _ = train_run(cfg, ds, Path(tmp) / "run")
        preds = model.predict_dataset(ds, test, n_points=int(n_points))
        without = np.array([unidirectional_chamfer(ds.cloud(int(i)), c) for i, c in zip(test, preds)])
    print(f"POE-M all microphones, {len(test)} test samples, {n_points} points: mean with dropout "
          f"{with_dropout.mean():.3f} mm, without {without.mean():.3f} mm")
    for stat in ("mean", "worst5_mean"):
        r = paired_bootstrap(with_dropout, without, stat, n_resamples=10_000, seed=0)
        print(f"  {stat}: with - without {r.difference:+.3f} mm, 95 % CI [{r.ci95[0]:+.3f}, {r.ci95[1]:+.3f}]; "
              f"dropout worse: {verdict(r.ci95, 'greater')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
