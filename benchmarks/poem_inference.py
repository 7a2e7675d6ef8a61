"""POE-M inference speed per frame: raw clip -> features -> key points -> mesh, on one core.

Plays the first trajectories of a dataset as a stream (time order) through a trained POE-M run
and times each stage per frame, with the ARAP solver warm-started from the previous frame, for a
few iteration budgets. The twin's samples are 0.5 s apart; ``--upsample k`` inserts k - 1
frames between consecutive samples with linearly interpolated key points to emulate a live
stream at k times the rate (the feature and MLP time per frame is measured on the real clips). Reports, for each budget, the mean per-frame time and the distance of
the streamed mesh from the converged mesh (500 iterations, tol 1e-9 from the rest mesh), and
as references measured in the same run: poe.arap per iteration vs libigl's ARAP per iteration
(``igl.arap_solve`` on the same mesh and handles), when libigl is installed.

Target: <= 10 ms per frame (issue 6).

    python benchmarks/poem_inference.py --run runs/poem [--data PATH] [--frames 200]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402


def _igl_per_iteration(V, F, handles, targets, iters=20):
    try:
        import igl
    except ImportError:
        return None
    V = np.ascontiguousarray(V, np.float64)
    F = np.ascontiguousarray(F, np.int64)
    b = np.ascontiguousarray(handles, np.int64)
    data = igl.ARAPData()
    data.max_iter = iters
    igl.arap_precomputation(V, F, 3, b, data)
    t = time.perf_counter()
    igl.arap_solve(np.ascontiguousarray(targets), data, V.copy())
    return (time.perf_counter() - t) / iters


def main(argv=None) -> int:
    import torch

    torch.set_num_threads(1)
    from poe.audio import FeatureExtractor
    from poe.data import PoeDataset
    from poe.models import POEM, load

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default="runs/table1/models/poe_m", help="a trained POE-M run directory (make reproduce writes this one)")
    ap.add_argument("--data", default=None, help="dataset (default: the run's summary.json 'dataset')")
    ap.add_argument("--frames", type=int, default=100, help="dataset samples streamed")
    ap.add_argument("--upsample", type=int, default=10, help="frames per dataset sample (interpolated)")
    ap.add_argument("--iters", default="1,2,3,5,10", help="ARAP iterations per frame to try")
    args = ap.parse_args(argv)
    run = Path(args.run)
    model = load(run)
    if not isinstance(model, POEM):
        raise SystemExit(f"{run}: not a POE-M run")
    data = args.data or json.loads((run / "summary.json").read_text())["dataset"]
    ds = PoeDataset(data)
    test = np.lexsort((ds.timestamp, ds.trajectory))[: args.frames]
    clips = ds.audio_batch(test)
    fx = FeatureExtractor(model.input.config, ds.background, sr=ds.sr)
    solver = model.solver  # factorise before timing
    print(f"POE-M inference, {len(test)} samples of {data} streamed as ~{args.upsample}x frames; mesh "
          f"{len(model.rest_vertices)} vertices (the envelope), {len(model.handle_ids)} handles; 1 thread")

    t = time.perf_counter()
    feats = np.stack([fx.transform(c) for c in clips])
    t_feat = (time.perf_counter() - t) / len(clips)
    t = time.perf_counter()
    kps = np.stack([model.regressor.predict_one(f) for f in feats])
    t_mlp = (time.perf_counter() - t) / len(clips)
    used = model.keypoints_used
    base = model.rest_vertices[model.handle_ids[used.sum():]]
    kps = np.asarray(model.finger.keypoint_positions)[None] + kps
    k = max(1, args.upsample)
    same = ds.trajectory[test][1:] == ds.trajectory[test][:-1]
    frames = [kps[0]]
    for a, b, s_ in zip(kps[:-1], kps[1:], same):
        frames.extend(a + (b - a) * t for t in (np.arange(1, k + 1) / k if s_ else [1.0]))
    targets = [np.concatenate([f[used], base]) for f in frames]
    converged = [solver.solve(h, max_iters=500, tol=1e-9, warm_start=False).vertices for h in targets]
    print(f"  features {1e3 * t_feat:.2f} ms/frame, key-point MLP {1e3 * t_mlp:.3f} ms/frame")
    rows = []
    for iters in [int(i) for i in args.iters.split(",")]:
        solver.solve(targets[0], max_iters=500, tol=1e-9, warm_start=False)  # stream starts converged
        err, t0 = [], time.perf_counter()
        for h, ref in zip(targets, converged):
            v = solver.solve(h, max_iters=iters, tol=0.0, warm_start=True).vertices
            err.append(np.linalg.norm(v - ref, axis=1))
        t_arap = (time.perf_counter() - t0) / len(targets)
        err = np.concatenate(err)
        total = t_feat + t_mlp + t_arap
        rows.append({"iters": iters, "arap_ms": 1e3 * t_arap, "total_ms": 1e3 * total,
                     "mean_err_mm": float(err.mean()), "p95_err_mm": float(np.percentile(err, 95))})
        print(f"  ARAP {iters:2d} it/frame: {1e3 * t_arap:6.2f} ms -> total {1e3 * total:6.2f} ms/frame "
              f"({'meets' if total <= 0.010 else 'misses'} 10 ms); vertices vs converged mesh: mean {err.mean():.3f} mm, "
              f"95th percentile {np.percentile(err, 95):.3f} mm")
    t0 = time.perf_counter()
    solver.solve(targets[0], max_iters=50, tol=0.0, warm_start=False)
    per_it = (time.perf_counter() - t0) / 50
    ref = _igl_per_iteration(model.rest_vertices, model.faces, model.handle_ids, targets[0])
    msg = f"  poe.arap {1e3 * per_it:.2f} ms/iteration"
    if ref is not None:
        msg += f"; libigl arap {1e3 * ref:.2f} ms/iteration (ratio poe/libigl {per_it / ref:.2f})"
    print(msg)
    ds.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
