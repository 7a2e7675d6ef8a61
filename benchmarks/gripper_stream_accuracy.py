"""What a gripper stream's iteration budget costs in accuracy against the ground truth.

The ground-truth side of ``benchmarks/gripper_stream_lag.py`` (which measures the distance to the
converged solve): the key points of ``--clips`` consecutive samples of a gripper dataset (each
finger's POE-M on each whole clip; consecutive samples are consecutive poses of a trajectory) are
joined by linear interpolation, ``--steps`` frames per transition, and every finger's stream
(:func:`poe.arap.solve_streams`, warm-started) solves each frame with each budget (iterations x
extrapolation). At the frames whose key points are a sample's own (every ``steps``-th frame after
the first), each finger's streamed mesh is scored as the evaluation scores POE-M (unidirectional
Chamfer, mm, from the sample's camera cloud to the mesh's surface samples), next to the stateless
mesh of the same key points (the evaluation's setting). Printed per budget: the mean over samples
(and fingers), the paired difference to the stateless mesh and to the 3-iteration linear budget
(the single finger's defaults), each with its 95 % bootstrap interval
(:func:`poe.eval.bootstrap.paired_bootstrap` over samples, each sample's fingers averaged).

    python benchmarks/gripper_stream_accuracy.py --runs runs/gripper_table/independent_all_drives_transfer \\
        --data runs/gripper_table/data/crosstalk_independent [--steps 1 8] [--clips 60] [--test-only]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # gripper_stream_lag, beside this script
from gripper_stream_lag import add_arguments, fingers_and_keypoints, smooth_sequence, start_streams  # noqa: E402

BUDGETS = [(2, "linear"), (2, "damped"), (3, "linear"), (3, "damped")]
REFERENCE = (3, "linear")   # each budget is also compared, paired, with the single finger's defaults


def streamed_at_samples(fingers, K: list, steps: int, iters: int, extrapolation: str) -> list:
    """Each finger's streamed mesh at the frames ``k * steps`` (``k >= 1``) of
    ``smooth_sequence(K, steps)``, the key points of sample ``k`` (samples 1 .. len(K) - 2); the
    stream starts with the stateless solve of sample 0's key points."""
    from poe.arap import solve_streams

    seq = smooth_sequence(K, steps)
    solvers, _ = start_streams(fingers, seq[0])
    out = []
    for t, kk in enumerate(seq[1:], start=1):
        hs = [p.model.mesher.handle_positions(np.asarray(x, np.float64)) for p, x in zip(fingers, kk)]
        res = solve_streams(solvers, hs, max_iters=iters, tol=fingers[0].model.mesher.tol, extrapolation=extrapolation)
        if t % steps == 0:
            out.append([r.vertices for r in res])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(ap, steps=[1, 8], clips=60)
    ap.add_argument("--test-only", action="store_true", help="score only the samples of the test split")
    args = ap.parse_args()
    from poe.data.gripper import GripperDataset
    from poe.eval.bootstrap import paired_bootstrap
    from poe.eval.chamfer import unidirectional_chamfer

    with GripperDataset(Path(args.data)) as g:
        fingers, K = fingers_and_keypoints(g, args.runs, args.scheme, args.clips)
        n = len(K)
        clouds = [[g.finger(i).cloud(k) for i in range(g.n_fingers)] for k in range(n)]
        test = set(g.finger(0).split["test"].tolist())
    scored = [k for k in range(1, n - 1) if not args.test_only or k in test]

    def score(meshes_of_sample) -> np.ndarray:   # (samples,): each sample's mean over fingers
        return np.array([np.mean([unidirectional_chamfer(clouds[k][i], p.model.surface_samples.points(V))
                                  for i, (p, V) in enumerate(zip(fingers, meshes_of_sample[k]))]) for k in scored])

    cold = score({k: [p.model.mesher.mesh(x, start=p.model.start_mode()) for p, x in zip(fingers, K[k])]
                  for k in scored})
    report = {"samples": len(scored), "fingers": len(fingers), "stateless_mm": round(float(cold.mean()), 4)}
    for steps in args.steps:
        scores = {}
        for iters, ext in BUDGETS:
            got = streamed_at_samples(fingers, K, steps, iters, ext)
            scores[iters, ext] = s = score({k: got[k - 1] for k in scored})
            d = paired_bootstrap(s, cold, n_resamples=5000)
            report[f"steps{steps}_{iters}iters_{ext}"] = {"mean_mm": round(float(s.mean()), 4),
                                                          "minus_stateless_mm": round(d.difference, 4),
                                                          "ci95": [round(c, 4) for c in d.ci95]}
        for iters, ext in BUDGETS:   # against REFERENCE (the single finger's defaults), paired
            if (iters, ext) != REFERENCE:
                d = paired_bootstrap(scores[iters, ext], scores[REFERENCE], n_resamples=5000)
                report[f"steps{steps}_{iters}iters_{ext}"].update(
                    minus_3iters_linear_mm=round(d.difference, 4), minus_3iters_linear_ci95=[round(c, 4) for c in d.ci95])
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
