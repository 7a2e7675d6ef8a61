"""GripperProprioceptor speed: one multi-array recording -> one mesh per finger, on one core.

Loads finger i's POE-M from ``<runs>/finger_<i>/models/poe_m`` (a condition folder of
``poe-eval --config configs/gripper_table.yaml``) and plays the gripper dataset ``--data`` (that
condition's re-synthesised recordings, un-gated) in time order. Four settings, each CPU ms per
frame (one thread; the CPU time is the better estimate of the idle-machine wall time on a shared
machine) next to the wall time (the ``stream_*`` settings: 3 iterations, ``"linear"``):

- ``cold_before`` / ``cold_after``: stateless calls (the evaluation's settings: ``poem.max_iters``
  from the nearest anchor), finger by finger (``batch=False``) / one ARAP batch of N frames
  (``batch=True``; the same bits, asserted);
- ``stream_rotations``: warm-started frames (live use), one ShapeStream per finger (the single
  finger's rotation warm start, ``poem.stream_max_iters`` iterations, ``"linear"``, in lockstep);
- ``stream_mesh``: one ARAP batch of N frames, each from its finger's previous mesh
  (``warm_start="mesh"``), the same iterations; ``stream_mesh_2iters``: that with 2 iterations;
- ``stream_rotations_checked_kp``: ``stream_rotations`` with the key points through each finger's
  ``model.predict_keypoints`` (every check per call: the path before ``FastKeypoints``; the same
  meshes, asserted).

``--compare DIR`` adds ``stream_compare``: ``stream_rotations`` with the models of another condition
folder on the same recordings (e.g. ``independent_all_drives_transfer``, whose features take every
finger's loopback), in the same frame-by-frame rotation, and its CPU ratio to ``stream_rotations``
(``compare_over_own``): the machine's drift cancels in it.

``push`` (the live loop's path, the GripperProprioceptor's streaming defaults: 2 iterations,
``extrapolation="damped"``, the fingers' streams in lockstep): the frames' clips joined into one
continuous recording, pushed in blocks of one hop (1/30 s) through :meth:`GripperProprioceptor.push`
(streaming features: each FFT frame computed once); ``push_separate``: the same with ``batch=False``
(each finger's stream solved on its own; the same meshes, asserted) and ``push_over_separate``;
``push_3iters_damped``: 3 iterations; ``push_3iters_linear``: 3 iterations, ``"linear"`` (the
defaults until 2026-12-25, the single finger's): CPU ms per window, ``push_features_cpu_ms`` the
feature part of ``push``; ``window``: the same windows each given whole to
:meth:`~GripperProprioceptor.meshes` (the live loop before ``push``), and ``push_over_window``.
``reference_open3d_cpu_ms``: Open3D's smoothed ARAP on the same envelope and
handles, 3 iterations for each of the fingers, timed in the same rotation (a reference for the
machine's speed: ``push_over_open3d`` carries across machines and hours where milliseconds do not).

``stream_*_mm_to_converged`` is the mean distance (mm) of a streamed mesh to the converged solve
(200 iterations) of the same key points. The settings take turns frame by frame, so that a drifting
load on a shared machine hits them alike. Target: < 15 ms per frame for 3 fingers (issue 26).

    python benchmarks/gripper_proprioceptor.py --runs runs/gripper_table/independent_transfer \
        --data runs/gripper_table/data/crosstalk_independent [--frames 60] [--scheme independent]
    python benchmarks/gripper_proprioceptor.py --quick     # builds a tiny 3-finger gripper table first (~2 min)
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _tiny_runs(tmp: Path) -> tuple[Path, Path]:
    """A 3-finger gripper table of 20 samples, 2 epochs (the models' cost per frame is the full one's)."""
    from poe.cli import evaluate

    sim = ["sim.n_samples=20", "sim.trajectory.samples_per_trajectory=10", "sim.camera.n_points=150",
           "grasp.probability=1.0"]
    train = ["train.epochs=2", "train.max_minutes=0", "poem.eval_anchors=16"]
    args = ["--config", str(REPO / "configs/gripper_table.yaml"), "--no-progress", f"out_dir={tmp}",
            f"gripper_table.data_dir={tmp / 'data'}", f"gripper_table.sim_config={REPO / 'configs/sim/gripper_tiny.yaml'}",
            "gripper_table.sim_overrides=[" + ", ".join(sim) + "]", "gripper_table.train_overrides=[" + ", ".join(train) + "]",
            "gripper_table.n_points=200", "gripper_table.bootstrap_resamples=50", "gripper_table.figure=false",
            "gripper_table.conditions=[{label: independent transfer, crosstalk: true, scheme: independent, kind: transfer}]"]
    if evaluate.main(args) != 0:
        raise SystemExit("gripper_proprioceptor --quick: building the tiny gripper table failed")
    out = tmp / "gripper_table"
    return out / "independent_transfer", out / "data" / "crosstalk_independent"


def _checked_keypoints(gp):
    def keypoints(features):
        for p in gp.fingers:
            p._require_mesh()
        return [p.model.predict_keypoints(np.asarray(x)[None])[0] for p, x in zip(gp.fingers, features)]
    return keypoints


def measure(runs: Path, data: Path, frames: int, scheme: str, compare: Path | None = None) -> dict:
    import torch
    from threadpoolctl import threadpool_limits

    from poe.audio.excitation import ExcitationConfig
    from poe.data.gripper import GripperDataset
    from poe.models.gripper import GripperProprioceptor
    from poe.models.proprioceptor import Proprioceptor

    torch.set_num_threads(1)
    ex = ExcitationConfig(scheme=scheme)
    with GripperDataset(data) as g, threadpool_limits(limits=1):
        fingers = [Proprioceptor.from_run(runs / f"finger_{i}" / "models" / "poe_m") for i in range(g.n_fingers)]
        n = min(frames, len(g))
        clips = [(g.audio(k), g.reference(k)) for k in range(n)]
        out = {"fingers": g.n_fingers, "frames": n, "loadavg_before": list(os.getloadavg())}
        settings = [("cold", "before", False, None, "rotations"), ("cold", "after", True, None, "rotations"),
                    ("stream", "rotations", True, None, "rotations"), ("stream", "mesh", True, None, "mesh"),
                    ("stream", "mesh_2iters", True, 2, "mesh"), ("stream", "rotations_checked_kp", True, None, "rotations")]
        gps, meshes, wall, cpu = {}, {}, {}, {}
        for mode, label, batch, iters, warm in settings:
            gp = GripperProprioceptor(fingers, excitation=ex, stream=mode == "stream", batch=batch, warm_start=warm,
                                      stream_iters=(iters or 0) if mode == "stream" else None, extrapolation="linear")
            gp.warm_up()
            if label == "rotations_checked_kp":   # the key points as before FastKeypoints (every check per call)
                gp.keypoints = _checked_keypoints(gp)
            key = (mode, label)
            gps[key], meshes[key], wall[key], cpu[key] = gp, [gp.meshes(*clips[0])], 0.0, 0.0   # first frame: untimed
        if compare is not None:
            other = [Proprioceptor.from_run(compare / f"finger_{i}" / "models" / "poe_m") for i in range(g.n_fingers)]
            gp = GripperProprioceptor(other, excitation=ex, stream=True, stream_iters=0, extrapolation="linear")
            gp.warm_up()
            key = ("stream", "compare")
            gps[key], meshes[key], wall[key], cpu[key] = gp, [gp.meshes(*clips[0])], 0.0, 0.0
        for clip, ref in clips[1:]:   # the settings take turns frame by frame
            for key, gp in gps.items():
                t0, c0 = time.perf_counter(), time.process_time()
                meshes[key].append(gp.meshes(clip, ref))
                wall[key] += time.perf_counter() - t0
                cpu[key] += time.process_time() - c0
        for (mode, label) in gps:
            out[f"{mode}_{label}_cpu_ms"] = round(1000 * cpu[mode, label] / (n - 1), 2)
            out[f"{mode}_{label}_wall_ms"] = round(1000 * wall[mode, label] / (n - 1), 2)
        if compare is not None:
            out["compare"] = str(compare)
            out["compare_over_own"] = round(cpu["stream", "compare"] / cpu["stream", "rotations"], 3)
        for a, b in zip(meshes["stream", "rotations"], meshes["stream", "rotations_checked_kp"]):
            assert all(np.array_equal(x, y) for x, y in zip(a, b)), "FastKeypoints changed the streamed meshes"
        for a, b in zip(meshes["cold", "before"], meshes["cold", "after"]):   # stateless: the same bits
            assert all(np.array_equal(x, y) for x, y in zip(a, b)), "cold: batched meshes differ from per-finger"
        gp = GripperProprioceptor(fingers, excitation=ex)
        conv = []
        for clip, ref in clips[1:]:
            kps = gp.keypoints(gp.features(clip, ref))
            conv.append([p.model.mesher.mesh(k, max_iters=200) for p, k in zip(fingers, kps)])
        for label in ("rotations", "mesh", "mesh_2iters"):
            d = [np.linalg.norm(m - c, axis=1).mean() for ms, cs in zip(meshes["stream", label][1:], conv)
                 for m, c in zip(ms, cs)]
            out[f"stream_{label}_mm_to_converged"] = round(float(np.mean(d)), 3)
        out.update(measure_push(fingers, clips, ex))
        out["loadavg_after"] = list(os.getloadavg())
    return out


def measure_push(fingers, clips, ex) -> dict:
    """The ``push`` settings and the Open3D reference (module doc), block by block in turn."""
    from poe.arap.open3d_compat import open3d_deform
    from poe.audio.stream import StreamingFeatureExtractor
    from poe.models.gripper import GripperProprioceptor

    rec = np.concatenate([c for c, _ in clips], axis=1)
    ref = np.concatenate([r for _, r in clips], axis=1)
    gps = {"push": GripperProprioceptor(fingers, excitation=ex, stream=True),
           "push_separate": GripperProprioceptor(fingers, excitation=ex, stream=True, batch=False),
           "push_3iters_damped": GripperProprioceptor(fingers, excitation=ex, stream=True, stream_iters=3),
           "push_3iters_linear": GripperProprioceptor(fingers, excitation=ex, stream=True, stream_iters=0,
                                                      extrapolation="linear")}
    main = gps["push"]
    hop, first = main.feature_streams[0].hop_samples, main.feature_streams[0].window_samples
    for gp in gps.values():
        gp.warm_up()
        gp.push(rec[:, :first], ref[:, :first])   # the first window: a cold solve, untimed
    feats = [StreamingFeatureExtractor(p.extractor, main.hop_s) for p in fingers]   # the feature part alone
    for fs, (clip, r) in zip(feats, main.split(rec[:, :first], ref[:, :first])):
        fs.push(clip, reference=r)
    m = fingers[0].model.mesher
    handles = [m.handle_positions(k) for k in main.keypoints(main.features(*clips[1]))]
    rest, faces = np.array(m.rest_vertices), np.array(m.faces)   # Open3D needs writeable arrays
    whole = GripperProprioceptor(fingers, excitation=ex, stream=True)   # the same windows, each whole
    whole.warm_up()
    whole.meshes(rec[:, :first], ref[:, :first])
    cpu = {k: 0.0 for k in (*gps, "window", "push_features", "reference_open3d")}
    windows, blocks = {k: 0 for k in gps}, 0
    for a in range(first, rec.shape[1] - hop + 1, hop):
        got = {}
        for key, gp in gps.items():
            c0 = time.process_time()
            got[key] = gp.push(rec[:, a:a + hop], ref[:, a:a + hop])
            cpu[key] += time.process_time() - c0
            windows[key] += len(got[key])
        for x, y in zip(got["push"], got["push_separate"]):   # lockstep: the same bits
            assert all(np.array_equal(u, v) for u, v in zip(x, y)), "push: lockstep meshes differ from separate streams"
        c0 = time.process_time()
        whole.meshes(rec[:, a + hop - first:a + hop], ref[:, a + hop - first:a + hop])
        cpu["window"] += time.process_time() - c0
        c0 = time.process_time()
        for fs, (clip, r) in zip(feats, main.split(rec[:, a:a + hop], ref[:, a:a + hop])):
            fs.push(clip, reference=r)
        c1 = time.process_time()
        for h in handles:
            open3d_deform(rest, faces, m.handle_ids, h, lam=m.lam, max_iters=3)
        cpu["push_features"] += c1 - c0
        cpu["reference_open3d"] += time.process_time() - c1
        blocks += 1
    out = {f"{k}_cpu_ms": round(1000 * cpu[k] / max(windows[k], 1), 2) for k in gps}
    out["push_over_separate"] = round(out["push_cpu_ms"] / out["push_separate_cpu_ms"], 3)
    out["window_cpu_ms"] = round(1000 * cpu["window"] / blocks, 2)
    out["push_over_window"] = round(out["push_cpu_ms"] / out["window_cpu_ms"], 3)
    out["push_features_cpu_ms"] = round(1000 * cpu["push_features"] / max(windows["push"], 1), 2)
    out["push_windows"] = windows["push"]
    out["reference_open3d_cpu_ms"] = round(1000 * cpu["reference_open3d"] / blocks, 2)
    out["push_over_open3d"] = round(out["push_cpu_ms"] / out["reference_open3d_cpu_ms"], 3)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs")
    ap.add_argument("--data")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--scheme", default="independent")
    ap.add_argument("--compare", help="another condition folder, timed beside --runs (stream_compare)")
    ap.add_argument("--quick", action="store_true", help="build a tiny 3-finger gripper table and time on it")
    args = ap.parse_args()
    if args.quick:
        with tempfile.TemporaryDirectory() as tmp:
            runs, data = _tiny_runs(Path(tmp))
            print(json.dumps(measure(runs, data, min(args.frames, 20), args.scheme), indent=1))
        return
    if not (args.runs and args.data):
        ap.error("--runs and --data (or --quick)")
    compare = Path(args.compare) if args.compare else None
    print(json.dumps(measure(Path(args.runs), Path(args.data), args.frames, args.scheme, compare), indent=1))


if __name__ == "__main__":
    main()
