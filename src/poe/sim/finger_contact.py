"""Finger-finger interpenetration of a gripper: detected and reported, not resolved.

The gripper twin solves every finger against the grasped object alone (docs/gripper.md), so bent
fingers can pass through each other. This module measures how often and how deep: finger j's
deformed outer envelope (:attr:`poe.finger.Finger.envelope`: outer wall and tip closed by the base
disk, watertight) is tested vertex by vertex against finger i's, both in the palm frame, with
Open3D's signed distance to a closed triangle mesh (``open3d.t.geometry.RaycastingScene``: negative
inside; the sign is the majority of 5 rays' intersection parities). ``depth[i, j]`` is the deepest vertex of finger j inside finger i (mm; 0 when none is).

Only vertices are tested, so two surfaces that cross between vertices (edge through edge) without a
vertex inside are missed; at the envelope's vertex spacing (about 1-2 mm) this misses overlaps
shallower than about that spacing.
"""

from __future__ import annotations

import logging

import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["pair_depths", "gripper_depths", "summarise_depths"]

# rays per query point for the inside / outside vote: with one ray Open3D misclassified a point
# 67 mm from finger 2's surface as inside it (sample 479 of the 1,200-sample gripper dataset; trimesh
# and 3, 5 or 9 rays agree it is outside)
_RAYS = 5


def pair_depths(envelopes, faces) -> np.ndarray:
    """(N, N) float64: ``depth[i, j]`` mm, the deepest vertex of envelope j inside envelope i (0: none).

    Parameters
    ----------
    envelopes : (N, ne, 3) float
        Every finger's deformed envelope vertices, one frame (the palm frame).
    faces : (me, 3) int
        The envelope's triangles (the same for every finger; a closed surface).
    """
    import open3d as o3d

    E = np.asarray(envelopes, np.float64)
    if E.ndim != 3 or E.shape[2] != 3:
        raise ValueError(f"envelopes: expected shape (N, ne, 3), got {E.shape}")
    F = np.asarray(faces)
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"faces: expected shape (me, 3), got {F.shape}")
    N = len(E)
    depth = np.zeros((N, N))
    tri = o3d.core.Tensor(F.astype(np.uint32))
    for i in range(N):
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(E[i].astype(np.float32)), tri)
        for j in range(N):
            if j != i:
                d = scene.compute_signed_distance(o3d.core.Tensor(E[j].astype(np.float32)), nsamples=_RAYS).numpy()
                depth[i, j] = max(0.0, -float(d.min()))
    return depth


def gripper_depths(dataset, samples=None, *, progress: bool = False) -> np.ndarray:
    """(S, N, N) :func:`pair_depths` of the ground-truth meshes of a simulated gripper dataset.

    ``dataset``: a :class:`poe.data.gripper.GripperDataset`; ``samples``: indices (default all).
    """
    idx = np.arange(len(dataset)) if samples is None else np.asarray(samples, dtype=np.int64)
    env = dataset.finger(0).finger.envelope
    it = idx
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(idx, unit="sample", desc="interpenetration")
    out = np.zeros((len(idx), dataset.n_fingers, dataset.n_fingers))
    for s, k in enumerate(it):
        E = [dataset.poses[i].to_palm(env.from_full(dataset.finger(i).mesh_vertices(int(k))))
             for i in range(dataset.n_fingers)]
        out[s] = pair_depths(np.stack(E), env.faces)
    return out


def summarise_depths(depths, thresholds=(0.0, 1.0, 3.0)) -> dict:
    """Per-sample worst pair of (S, N, N) depths: the fraction of samples above each threshold (mm),
    and the median / 95th percentile / max depth of the samples with any interpenetration."""
    D = np.asarray(depths, np.float64)
    worst = D.reshape(len(D), -1).max(axis=1) if len(D) else np.zeros(0)
    hit = worst[worst > 0]
    out = {"samples": int(len(D)), **{f"fraction_over_{t:g}mm": float(np.mean(worst > t)) if len(D) else 0.0
                                      for t in thresholds}}
    if hit.size:
        out.update(median_mm=float(np.median(hit)), p95_mm=float(np.percentile(hit, 95)), max_mm=float(hit.max()))
    return out
