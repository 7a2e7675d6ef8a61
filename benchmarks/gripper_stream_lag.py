"""How far a warm-started gripper stream trails the converged ARAP answer, per iteration budget.

The accuracy side of ``benchmarks/gripper_proprioceptor.py``'s timings: finger i's key points of
``--clips`` consecutive clips of a gripper dataset (its POE-M on each whole clip) are joined into
smooth motion by linear interpolation, ``--steps`` frames per transition (8 frames at 30 Hz: a pose
change every 0.27 s, fast; 30: slow), and every finger's stream (:meth:`poe.arap.SmoothedARAP.solve`
with ``warm_start=True``, the ShapeStream path) solves each frame with 2 and 3 iterations and each
``extrapolation`` of the rotations in time (:mod:`poe.arap.warm_start`: linear, damped, none). Printed: the mean (and 95th percentile) distance,
mm, of a streamed mesh's vertices to the 200-iteration solve of the same key points, after the first
transition; and how far the converged mesh moves per frame.

    python benchmarks/gripper_stream_lag.py --runs runs/gripper_table/independent_all_drives_transfer \
        --data runs/gripper_table/data/crosstalk_independent [--steps 1 8 30] [--clips 12]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def smooth_sequence(keypoints: list, steps: int) -> list:
    """Frames ``[(7, 3) per finger]`` interpolated linearly between consecutive clips' key points."""
    out = []
    for a, b in zip(keypoints[:-1], keypoints[1:]):
        for t in range(steps):
            w = t / steps
            out.append([(1 - w) * x + w * y for x, y in zip(a, b)])
    return out


def start_streams(fingers, keypoints) -> tuple[list, list]:
    """One solver fork per finger, started on ``keypoints`` (7, 3) per finger by the stateless solve
    (the nearest anchor, the model's iterations): ``(solvers, meshes)``."""
    solvers, meshes = [], []
    for p, k in zip(fingers, keypoints):
        m = p.model.mesher
        sol = m.solver.fork()
        sol.reset()
        meshes.append(sol.solve(m.handle_positions(np.asarray(k, np.float64)), max_iters=m.max_iters, tol=m.tol,
                                initial=m.anchor_meshes()[m.nearest_anchor(k)]).vertices)
        solvers.append(sol)
    return solvers, meshes


def lag(fingers, seq, converged, iters: int, extrapolation: str, skip: int) -> list[float]:
    """Mean vertex distance (mm) of each streamed mesh (after ``skip`` frames) to the converged one."""
    solvers, _ = start_streams(fingers, seq[0])
    d = []
    for t, kk in enumerate(seq[1:], start=1):
        for i, (p, k) in enumerate(zip(fingers, kk)):
            m = p.model.mesher
            V = solvers[i].solve(m.handle_positions(np.asarray(k, np.float64)), max_iters=iters, tol=m.tol,
                                 warm_start=True, extrapolation=extrapolation).vertices
            if t > skip:
                d.append(float(np.linalg.norm(V - converged[t][i], axis=1).mean()))
    return d


def add_arguments(ap: argparse.ArgumentParser, steps: list[int], clips: int) -> None:
    """The options this benchmark shares with ``gripper_stream_accuracy.py``."""
    ap.add_argument("--runs", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--scheme", default="independent")
    ap.add_argument("--steps", type=int, nargs="+", default=steps)
    ap.add_argument("--clips", type=int, default=clips)


def fingers_and_keypoints(g, runs, scheme: str, clips: int) -> tuple[list, list]:
    """Each finger's POE-M of the condition folder ``runs`` and its key points on the first ``clips``
    clips of the open GripperDataset ``g`` (whole clips, in time order)."""
    from poe.audio.excitation import ExcitationConfig
    from poe.models.gripper import GripperProprioceptor
    from poe.models.proprioceptor import Proprioceptor

    fingers = [Proprioceptor.from_run(Path(runs) / f"finger_{i}" / "models" / "poe_m") for i in range(g.n_fingers)]
    gp = GripperProprioceptor(fingers, excitation=ExcitationConfig(scheme=scheme))
    return fingers, [gp.keypoints(gp.features(g.audio(k), g.reference(k))) for k in range(min(clips, len(g)))]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(ap, steps=[8, 30], clips=12)
    args = ap.parse_args()
    from poe.data.gripper import GripperDataset

    with GripperDataset(Path(args.data)) as g:
        fingers, K = fingers_and_keypoints(g, args.runs, args.scheme, args.clips)
    for steps in args.steps:
        seq = smooth_sequence(K, steps)
        conv = [[p.model.mesher.mesh(k, max_iters=200) for p, k in zip(fingers, kk)] for kk in seq]
        move = np.mean([np.linalg.norm(a - b, axis=1).mean() for t in range(1, len(seq)) for a, b in zip(conv[t], conv[t - 1])])
        print(f"{steps} frames per transition ({len(seq)} frames, {len(fingers)} fingers): converged mesh moves "
              f"{move:.3f} mm per frame")
        for iters in (2, 3):
            for ext in ("linear", "damped", "none"):
                d = lag(fingers, seq, conv, iters, ext, skip=steps)
                print(f"  {iters} iterations, extrapolation {ext:6s}: {np.mean(d):.3f} mm to converged "
                      f"(95th percentile {np.percentile(d, 95):.3f})")


if __name__ == "__main__":
    main()
