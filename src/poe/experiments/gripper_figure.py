"""The gripper table's figure (finger meshes on a grasped object vs the ground truth) and the
:class:`poe.models.gripper.GripperProprioceptor` benchmark on the condition's recordings."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from ..data.gripper import GripperDataset

__all__ = ["figure_and_benchmark", "object_mesh"]

_SHAPES = {0: "sphere", 1: "cylinder", 2: "box"}


def object_mesh(row: np.ndarray):
    """The grasped object of a ``grasp.npz`` row as a trimesh (palm frame), None without object."""
    import trimesh

    if not np.isfinite(row[0]):
        return None
    shape, c, R, h = _SHAPES[int(row[0])], row[1:4], row[4:13].reshape(3, 3), row[13:16]
    if shape == "sphere":
        m = trimesh.creation.icosphere(subdivisions=2, radius=h[0])
    elif shape == "cylinder":
        m = trimesh.creation.cylinder(radius=h[0], height=2 * h[2], sections=24)
    else:
        m = trimesh.creation.box(extents=2 * h)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, c
    m.apply_transform(T)
    return m


def _pick(g: GripperDataset, test: np.ndarray) -> int:
    n_touch = np.sum([g.finger(i).contact[test] for i in range(g.n_fingers)], axis=0)
    has_obj = np.isfinite(g.objects[test, 0])
    score = n_touch + 0.5 * has_obj
    return int(test[int(np.argmax(score))])


def _bench(gp, g: GripperDataset, frames: np.ndarray) -> tuple[float, float]:
    from threadpoolctl import threadpool_limits

    from ..models.gripper import GripperProprioceptor

    import torch

    torch.set_num_threads(1)
    with threadpool_limits(limits=1):
        gp.meshes(g.audio(int(frames[0])), g.reference(int(frames[0])))   # warm-up (anchor meshes)
        t = []
        for k in frames:
            t0 = time.perf_counter()
            gp.meshes(g.audio(int(k)), g.reference(int(k)))
            t.append(time.perf_counter() - t0)
        gs = GripperProprioceptor(gp.fingers, gp.channels, gp.reference_channels, excitation=gp.excitation,
                                  poses=gp.poses, stream=True)
        ts = []
        for k in frames:
            t0 = time.perf_counter()
            gs.meshes(g.audio(int(k)), g.reference(int(k)))
            ts.append(time.perf_counter() - t0)
    return 1000 * float(np.median(t)), 1000 * float(np.median(ts[1:] or ts))


def pick_condition(conditions):
    """The condition drawn and timed: independent noises with every drive, else with the own loopback,
    else the first with cross-talk, else the first."""
    for want in ("independent all-drives transfer", "independent transfer"):
        c = next((c for c in conditions if c.label == want), None)
        if c is not None:
            return c
    return next((c for c in conditions if c.crosstalk), conditions[0])


def figure_and_benchmark(data_dir, gt, runs: dict, sim_cfg, out_dir: Path) -> dict:
    """Draw ``gripper_meshes.png`` and time the GripperProprioceptor; returns the numbers.

    ``data_dir(condition)`` is the folder of that condition's (un-gated) recordings."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..models.gripper import GripperProprioceptor
    from ..models.proprioceptor import Proprioceptor

    cond = pick_condition(gt.conditions)
    N = sim_cfg.gripper.n_fingers
    fingers = [Proprioceptor.from_run(runs[(f"POE-M {cond.label}", i)]) for i in range(N)]
    ex = dataclasses.replace(sim_cfg.excitation, scheme=cond.scheme)
    with GripperDataset(data_dir(cond)) as g:
        gp = GripperProprioceptor(fingers, excitation=ex, poses=g.poses)
        test = np.asarray(g.finger(0).split["test"])
        k = _pick(g, test)
        pred = gp.meshes_palm(g.audio(k), g.reference(k))
        truth = [g.mesh_palm(i, k) for i in range(N)]
        truth_faces = np.asarray(g.finger(0).finger.faces)
        obj = object_mesh(g.objects[k])
        ms, ms_stream = _bench(gp, g, test[: min(len(test), 20)])
    faces = fingers[0].faces
    fig = plt.figure(figsize=(10, 5))
    for col, (title, meshes, F) in enumerate([("ground truth", truth, truth_faces),
                                              (f"POE-M, {cond.label}", pred, faces)]):
        ax = fig.add_subplot(1, 2, col + 1, projection="3d")
        for i, V in enumerate(meshes):
            ax.plot_trisurf(V[:, 0], V[:, 1], V[:, 2], triangles=F, color=f"C{i}", alpha=0.3, linewidth=0)
        if obj is not None:   # drawn last and opaque: matplotlib does not depth-sort across surfaces
            ax.plot_trisurf(obj.vertices[:, 0], obj.vertices[:, 1], obj.vertices[:, 2], triangles=obj.faces,
                            color="red", alpha=0.9, linewidth=0)
        ax.set_title(f"{title} (sample {k})")
        ax.set_box_aspect((1, 1, 1.4))
        ax.set_xlim(-60, 60), ax.set_ylim(-60, 60), ax.set_zlim(0, 120)
    fig.tight_layout()
    fig.savefig(out_dir / "gripper_meshes.png", dpi=110)
    plt.close(fig)
    from scipy.spatial import cKDTree

    err = [float(np.mean(cKDTree(t).query(p)[0])) for p, t in zip(pred, truth)]
    return {"condition": cond.label, "sample": k, "mesh_to_truth_mm": err, "ms_per_frame": ms,
            "ms_per_frame_stream": ms_stream, "frames": int(min(len(test), 20))}
