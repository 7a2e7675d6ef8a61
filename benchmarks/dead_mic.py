"""One dead microphone at inference: mean Chamfer on the test split with each microphone zeroed.

For a trained acoustic run, the test clips go through the features with all microphones and
with microphone k set to zero (a dead capsule or an unplugged wire, k = 1..6), then through the
model; the unidirectional Chamfer distance (observed -> predicted, mm) is averaged over the test
split. Issue 18's target: every one-dead row <= 1.5x the all-microphone mean. ::

    python benchmarks/dead_mic.py --run runs/table1/models/poe_m --data data/sim/default-<hash>.h5

Prints a table and writes it as JSON with ``--out``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def dead_mic_errors(model, ds, indices, *, batch: int = 64) -> dict[str, float]:
    """Mean unidirectional Chamfer (mm) of ``model`` on samples ``indices``: all mics, then each zeroed."""
    from poe.audio import FeatureExtractor, mic_name
    from poe.eval import unidirectional_chamfer

    fx = FeatureExtractor(model.input.config, ds.background, sr=ds.sr)
    idx = np.asarray(indices)
    out = {}
    for dead in [None, *range(ds.finger.n_mics)]:
        errs = []
        for s in range(0, len(idx), batch):
            part = idx[s: s + batch]
            clips = np.array(ds.audio_batch(part))
            if dead is not None:
                clips[:, dead] = 0
            x = fx.transform_batch(clips)
            for i, cloud in zip(part, model.predict(x)):
                errs.append(unidirectional_chamfer(ds.cloud(int(i)), cloud))
        out["all" if dead is None else f"{mic_name(dead)} dead"] = float(np.mean(errs))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", action="append", required=True, help="run directory (repeat to compare runs)")
    p.add_argument("--data", required=True, help="format-v1 dataset the runs were trained on")
    p.add_argument("--n", type=int, default=0, help="first n test samples only (0: the whole test split)")
    p.add_argument("--out", default=None, help="write the results as JSON here")
    args = p.parse_args(argv)

    from poe.data import PoeDataset
    from poe.models import load

    results = {}
    with PoeDataset(args.data) as ds:
        test = np.asarray(ds.split["test"])
        test = test[: args.n] if args.n else test
        for run in args.run:
            t0 = time.perf_counter()
            model = load(run)
            res = dead_mic_errors(model, ds, test)
            ratio = {k: v / res["all"] for k, v in res.items()}
            results[run] = {"mean_mm": res, "ratio_to_all": ratio, "n_test": int(len(test)),
                            "mic_dropout": getattr(getattr(model.config, "poem", None), "mic_dropout", None),
                            "seconds": round(time.perf_counter() - t0, 1)}
            print(f"\n{run} ({len(test)} test samples, {results[run]['seconds']} s)")
            print("| condition | mean mm | x all mics |\n|---|---:|---:|")
            for k, v in res.items():
                print(f"| {k} | {v:.2f} | {ratio[k]:.2f} |")
            print(f"worst one-dead ratio: {max(r for k, r in ratio.items() if k != 'all'):.2f} (target <= 1.5)")
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
