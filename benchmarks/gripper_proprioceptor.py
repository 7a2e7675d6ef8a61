"""GripperProprioceptor speed: one multi-array recording -> one mesh per finger, on one core.

Loads finger i's POE-M from ``<runs>/finger_<i>/models/poe_m`` (a condition folder of
``poe-eval --config configs/gripper_table.yaml``) and plays the gripper dataset ``--data`` (that
condition's re-synthesised recordings, un-gated) in time order: stateless calls (the evaluation's
settings) and a warm-started stream (live use); wall and CPU time per frame (on a shared machine
the CPU time is the better estimate of the idle-machine wall time). Target: < 15 ms per frame for 3 fingers (issue 26).

    python benchmarks/gripper_proprioceptor.py --runs runs/gripper_table/independent_transfer \
        --data runs/gripper_table/data/independent_transfer [--frames 60] [--scheme independent]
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--scheme", default="independent")
    args = ap.parse_args()
    import torch
    from threadpoolctl import threadpool_limits

    from poe.audio.excitation import ExcitationConfig
    from poe.data.gripper import GripperDataset
    from poe.models.gripper import GripperProprioceptor
    from poe.models.proprioceptor import Proprioceptor

    torch.set_num_threads(1)
    with GripperDataset(args.data) as g, threadpool_limits(limits=1):
        fingers = [Proprioceptor.from_run(Path(args.runs) / f"finger_{i}" / "models" / "poe_m") for i in range(g.n_fingers)]
        n = min(args.frames, len(g))
        clips = [(g.audio(k), g.reference(k)) for k in range(n)]
        out = {"fingers": g.n_fingers, "frames": n}
        for mode in ("stateless", "stream"):
            gp = GripperProprioceptor(fingers, excitation=ExcitationConfig(scheme=args.scheme), poses=g.poses,
                                      stream=mode == "stream")
            gp.meshes(*clips[0])     # warm-up: anchor meshes, first (cold) stream frame
            t, c = [], []
            for clip, ref in clips[1:]:
                t0, c0 = time.perf_counter(), time.process_time()
                gp.meshes(clip, ref)
                t.append(time.perf_counter() - t0)
                c.append(time.process_time() - c0)
            out[f"{mode}_ms_median"] = 1000 * float(np.median(t))
            out[f"{mode}_ms_mean"] = 1000 * float(np.mean(t))
            out[f"{mode}_cpu_ms_median"] = 1000 * float(np.median(c))   # CPU time: less sensitive to a loaded machine
        print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
