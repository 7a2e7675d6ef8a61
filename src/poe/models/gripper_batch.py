"""The batched work of :class:`poe.models.gripper.GripperProprioceptor`: the N fingers' ARAP solves
as one batch, each finger's mesh equal (bit for bit) to its own solve alone.

* **Features and key points** stay finger by finger: each finger's own extractor and MLP (their
  backgrounds and weights differ). One framing of the N clips together was measured slower (3
  fingers: 6-8 ms against 2.3-2.6 ms, the framed copy of 21 rows falls out of the cache).
* **ARAP.** The fingers of a gripper share one rest envelope and handle set, so their N ARAP
  problems are one :meth:`poe.arap.SmoothedARAP.solve` of ``(N, k, 3)`` targets through one solver
  (a fork of finger 0's: the same factorisation), which gives frame by frame what separate solves
  give. Frames are grouped by (iterations, tolerance) when the fingers' settings differ.

* **Key points** (:class:`FastKeypoints`): each finger's own network on its own standardised
  features, the same operations as :meth:`poe.models.poem.POEM.predict_keypoints` (the same bits,
  tested), with the model checks done once instead of every frame (fitted, the feature dimension
  recomputed from the feature config, the mesh-model test).

Streaming (``stream=True``) starts every frame after the first from each finger's previous mesh
(``initial=previous``, ``poem.stream_max_iters`` iterations). A batch cannot carry the previous
rotations (``warm_start`` is single-frame only in :mod:`poe.arap`), so this is the *previous-mesh*
warm start, not :class:`~poe.models.proprioceptor.ShapeStream`'s rotation warm start; its oracle is
a per-finger ``solver.solve(handles, initial=previous, max_iters=stream_max_iters)`` (tested), and
it is measured next to ShapeStream's in docs/gripper.md.
"""

from __future__ import annotations

import logging

import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["shared_solver", "BatchedMeshes", "FastKeypoints"]


def shared_solver(fingers):
    """A fork of finger 0's :class:`poe.arap.SmoothedARAP` when every finger is POE-M on the same
    rest envelope, faces, handles and smoothing weight (the one solver of a batch), else None."""
    if not all(p.predicts_meshes for p in fingers):
        return None
    ms = [p.model.mesher for p in fingers]
    m0 = ms[0]
    for m in ms[1:]:
        if not (m.lam == m0.lam and np.array_equal(m.rest_vertices, m0.rest_vertices)
                and np.array_equal(m.faces, m0.faces) and np.array_equal(m.handle_ids, m0.handle_ids)):
            logger.info("GripperProprioceptor: the fingers' meshers differ; ARAP solved finger by finger")
            return None
    return m0.solver.fork()


class BatchedMeshes:
    """N fingers' meshes from their key points through one shared solver (see the module doc).

    Parameters
    ----------
    fingers : list of Proprioceptor
        POE-M predictors whose meshers share the envelope (:func:`shared_solver`).
    solver : poe.arap.SmoothedARAP
        The shared solver (its own work arrays).
    stream : bool
        Start each frame after the first from the previous mesh.
    stream_iters : int, optional
        Iterations of those frames (default: each finger's ``poem.stream_max_iters``).
    """

    def __init__(self, fingers, solver, *, stream: bool = False, stream_iters: int | None = None):
        if stream_iters is not None and (not isinstance(stream_iters, int) or stream_iters < 1):
            raise ValueError(f"stream_iters: expected an integer >= 1 or None, got {stream_iters!r}")
        self.fingers, self.solver, self.stream = list(fingers), solver, bool(stream)
        self.stream_iters = stream_iters
        self.previous: list[np.ndarray] | None = None

    def reset(self) -> None:
        self.previous = None

    def warm_up(self) -> None:
        """Solve every finger's anchor meshes now (the one-off work of the first frame)."""
        for p in self.fingers:
            if p.model.mesher.anchors is not None:
                p.model.mesher.anchor_meshes()

    def plan(self, keypoints):
        """Per finger ``(handles (k, 3), initial (n, 3) or None, max_iters, tol)`` of this frame."""
        out = []
        for i, (p, kp) in enumerate(zip(self.fingers, keypoints)):
            model = p.model
            mesher, poem = model.mesher, model.config.poem
            kp = np.asarray(kp, np.float64)
            handles = mesher.handle_positions(kp)
            if self.stream and self.previous is not None and poem.warm_start:
                iters = poem.stream_max_iters if self.stream_iters is None else self.stream_iters
                out.append((handles, self.previous[i], int(iters), mesher.tol))
                continue
            initial = None
            if model.start_mode() == "anchor" and mesher.anchors is not None:
                initial = mesher.anchor_meshes()[mesher.nearest_anchor(kp)]
            out.append((handles, initial, int(mesher.max_iters), mesher.tol))
        return out

    def meshes(self, keypoints) -> list[np.ndarray]:
        """One mesh (n, 3) float64 mm per finger from its key points (7, 3) mm."""
        plan = self.plan(keypoints)
        out: list[np.ndarray | None] = [None] * len(plan)
        groups: dict[tuple, list[int]] = {}
        for i, (_, _, iters, tol) in enumerate(plan):
            groups.setdefault((iters, tol), []).append(i)
        rest = self.solver.rest
        for (iters, tol), idx in groups.items():
            H = np.stack([plan[i][0] for i in idx])
            init = np.stack([rest if plan[i][1] is None else plan[i][1] for i in idx])
            V = self.solver.solve(H, max_iters=iters, tol=tol, initial=init).vertices
            for j, i in enumerate(idx):
                out[i] = V[j]
        if self.stream:
            self.previous = out
        return out


class FastKeypoints:
    """Every finger's key points (7, 3) from its feature vector, bit for bit
    :meth:`POEM.predict_keypoints <poe.models.poem.POEM.predict_keypoints>`, the checks hoisted.

    Parameters
    ----------
    fingers : list of Proprioceptor
        POE-M predictors (fitted; checked here once).
    """

    def __init__(self, fingers):
        self.specs = []
        for p in fingers:
            p._require_mesh()
            m = p.model
            m._check_fitted()
            judge = m.handles_dead_mics and m.input.config.db
            self.specs.append((m, int(m.input_dim), len(m.input.config.mic_indices), judge,
                               float(m.config.poem.dead_mic_db), np.asarray(m.finger.keypoint_positions)[None],
                               ~np.asarray(m.keypoints_used)))

    def __call__(self, features) -> list[np.ndarray]:
        """Key points (7, 3) float64 mm per finger from its features (input_dim,) (NaN: unused key points)."""
        import torch

        out = []
        with torch.no_grad():
            for (m, dim, n_mics, judge, thr, rest, unused), x in zip(self.specs, features):
                x = np.asarray(x, np.float32)
                x = x[None] if x.ndim == 1 else x
                if x.shape != (1, dim):
                    raise ValueError(f"inputs: expected shape (k, {dim}), got {np.shape(x)}"
                                     f" (feature dimension {np.shape(x)[-1] if np.ndim(x) else 0} does not match the model)")
                reg = m.regressor
                dead = np.zeros((1, reg.n_groups), np.float32)
                if judge:
                    d = x.reshape(1, n_mics, -1).mean(axis=2) < thr
                    if d.any():
                        logger.debug("POE-M: leaving out dead microphone(s) %s", sorted(set(np.nonzero(d)[1].tolist())))
                    dead = d.astype(np.float32)
                z = reg.x_norm.transform(x)
                if reg.masked and not dead.any():   # z * 1 is z: the input is [z, 0] (net_input's bits)
                    inp = torch.from_numpy(np.concatenate([z, dead], axis=1))
                else:
                    inp = reg.net_input(torch.as_tensor(z), torch.as_tensor(dead))
                y = _forward(reg.net, inp).numpy()
                kp = rest + reg.y_norm.inverse(y).astype(np.float64).reshape(1, reg.n_keypoints, 3)
                kp[:, unused] = np.nan
                out.append(kp[0])
        return out


def _forward(net, x):
    """``net(x)`` for an eval-mode ``Sequential`` of Linear / ReLU / Dropout layers through the same
    kernels without the module-call machinery (any other network: ``net(x)``)."""
    import torch

    if net.training or not isinstance(net, torch.nn.Sequential):
        return net(x)
    for layer in net:
        if isinstance(layer, torch.nn.Linear):
            x = torch.nn.functional.linear(x, layer.weight, layer.bias)
        elif isinstance(layer, torch.nn.ReLU):
            x = torch.relu(x)
        elif not isinstance(layer, torch.nn.Dropout):
            x = layer(x)
    return x
