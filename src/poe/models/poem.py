"""POE-M: acoustic features -> key points (MLP) -> full watertight mesh (smoothed ARAP).

At inference the seven predicted key points and the fixed base vertices are the handles of
:class:`poe.arap.SmoothedARAP` on the finger's rest *envelope* (:attr:`poe.finger.Finger.envelope`:
the outer wall and tip closed by the base disk, a watertight mesh; the cavity wall of the full
mesh is left out because surface ARAP driven by outside key points could not move it). lam is
5e-4. The prediction compared with an observed cloud is the deformed mesh *surface*:
``poem.surface_points`` (8,000) points drawn once, deterministically (seed 0), area-weighted on
the outer wall and tip faces of the rest envelope, mapped through the deformed vertices with
fixed barycentric coordinates (:class:`~poe.models.surface_samples.SurfaceSamples`). The mesh
vertices themselves are available from :meth:`POEM.predict_meshes` (faces: :attr:`POEM.faces`).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from .base import ShapeModel, read_checkpoint, write_checkpoint
from .inputs import AudioInput, check_indices, keypoint_targets
from .keypoint_mlp import KeypointRegressor
from .surface_samples import SurfaceSamples, envelope_outer_face_mask

logger = logging.getLogger(__name__)

__all__ = ["POEM"]


class POEM(ShapeModel):
    """POE-M (key-point MLP + smoothed ARAP).

    Attributes
    ----------
    regressor : KeypointRegressor
    keypoints_used : (7,) bool
        Key points that are ARAP handles: those visible in at least ``poem.min_visible_fraction``
        of the training samples (a marker the camera never saw has no supervision).
    handle_ids : (h,) int64
        ARAP handles (envelope vertex ids): the used key-point vertices, then the base vertices.
    faces : (me, 3) int64
        Triangles of the predicted meshes (the envelope's).
    """

    kind = "poem"

    def __init__(self, config, finger):
        super().__init__(config, finger)
        self.input = AudioInput(config.features)
        self.regressor = KeypointRegressor(self.input.dim, finger.n_keypoints, config.poem.mlp)
        self.keypoints_used = np.ones(finger.n_keypoints, bool)
        self.anchor_keypoints = None  # (a, 3 * used) anchor poses for eval_start="anchor"
        self._anchor_meshes = None
        self._solver = None
        self._samples = None

    # -- geometry helpers --------------------------------------------------------------------
    @property
    def rest_vertices(self) -> np.ndarray:
        """(ne, 3) rest vertices of the deformed mesh (the finger's envelope)."""
        return np.asarray(self.finger.envelope.vertices)

    @property
    def faces(self) -> np.ndarray:
        """(me, 3) int64 triangles of the predicted meshes (the finger's envelope)."""
        return np.asarray(self.finger.envelope.faces)

    @property
    def handle_ids(self) -> np.ndarray:
        env = self.finger.envelope
        kp = np.asarray(env.keypoint_ids, np.int64)[self.keypoints_used]
        base = np.setdiff1d(np.asarray(env.base_ids, np.int64), kp)
        return np.concatenate([kp, base])

    @property
    def solver(self):
        """The factorised :class:`poe.arap.SmoothedARAP` of the rest envelope (built on first use)."""
        if self._solver is None:
            from ..arap import SmoothedARAP

            self._solver = SmoothedARAP(self.rest_vertices, self.faces, self.handle_ids, lam=self.config.poem.lam)
        return self._solver

    @property
    def surface_samples(self) -> SurfaceSamples:
        """The fixed surface samples used as POE-M's predicted cloud."""
        if self._samples is None:
            env = self.finger.envelope
            mask = envelope_outer_face_mask(env) if self.config.poem.surface == "outer" else None
            self._samples = SurfaceSamples(env.vertices, env.faces, self.config.poem.surface_points,
                                           seed=0, face_mask=mask)
        return self._samples

    # -- training ----------------------------------------------------------------------------
    def fit(self, ds, fit_indices, val_indices, *, metrics=None) -> dict:
        """Train the key-point MLP (masked MSE on marker displacements), early-stopping on validation."""
        fit_idx = check_indices(ds, fit_indices)
        val_idx = check_indices(ds, val_indices)
        self.finger = ds.finger
        disp, vis = keypoint_targets(ds, fit_idx)  # raises for a dataset without key points
        if len(val_idx) and ds.keypoint_visible[val_idx].any():
            dv, vv = keypoint_targets(ds, val_idx)
        else:  # no validation markers: the validation loss is 0 and training runs its epochs
            dv = np.zeros((len(val_idx), self.finger.n_keypoints, 3), np.float32)
            vv = np.zeros((len(val_idx), self.finger.n_keypoints), bool)
        self.input.fit(ds)
        self.config.features = self.input.config
        self.regressor = KeypointRegressor(self.input.dim, self.finger.n_keypoints, self.config.poem.mlp)
        share = vis.mean(axis=0)
        self.keypoints_used = share >= max(self.config.poem.min_visible_fraction, 1e-12)
        self._solver = None
        if not self.keypoints_used.all():
            logger.warning("POE-M: key point(s) %s visible in fewer than %.1f%% of the training samples; they are "
                           "not ARAP handles", np.flatnonzero(~self.keypoints_used).tolist(),
                           100 * self.config.poem.min_visible_fraction)
        x, xv = self.input(ds, fit_idx), self.input(ds, val_idx)
        info = self.regressor.fit(x, disp, vis, xv, dv, vv, self.config.train, metrics=metrics)
        self.fitted = True
        self._select_anchors(x)
        info["keypoints_used"] = np.flatnonzero(self.keypoints_used).tolist()
        info["keypoint_visible_share"] = [round(float(v), 4) for v in share]
        return info

    # -- inference ---------------------------------------------------------------------------
    def predict_keypoints(self, x) -> np.ndarray:
        """Key-point positions (k, 7, 3) float64 mm for features ``x`` (k, input_dim).

        Key points that are not handles (never seen in training, see ``keypoints_used``) are NaN.
        """
        self._check_fitted()
        kp = np.asarray(self.finger.keypoint_positions)[None] + self.regressor.predict(self.check_inputs(x))
        kp[:, ~self.keypoints_used] = np.nan
        return kp

    def mesh_from_keypoints(self, keypoints, *, warm_start: bool | None = None,
                            max_iters: int | None = None) -> np.ndarray:
        """Smoothed-ARAP envelope mesh (ne, 3) float64 with the key points (7, 3) and the rest base as handles.

        Rows of unused key points (``~keypoints_used``) are ignored. ``warm_start`` defaults to
        ``poem.warm_start``, ``max_iters`` to ``poem.max_iters``.
        """
        kp = np.asarray(keypoints, np.float64)
        if kp.shape != (self.finger.n_keypoints, 3):
            raise ValueError(f"keypoints: expected shape ({self.finger.n_keypoints}, 3), got {kp.shape}")
        kp = kp[self.keypoints_used]
        if not np.all(np.isfinite(kp)):
            raise ValueError("keypoints: the used key points must be finite")
        base = self.rest_vertices[self.handle_ids[len(kp):]]
        warm = self.config.poem.warm_start if warm_start is None else warm_start
        iters = self.config.poem.max_iters if max_iters is None else int(max_iters)
        res = self.solver.solve(np.concatenate([kp, base]), max_iters=iters,
                                tol=self.config.poem.tol, warm_start=warm)
        return res.vertices

    def predict_meshes(self, x, *, max_iters: int | None = None) -> list[np.ndarray]:
        """Deformed envelope vertices (ne, 3) for each row of ``x``, solved in the given order
        (each warm-started from the previous one when ``poem.warm_start``)."""
        return [self.mesh_from_keypoints(kp, max_iters=max_iters) for kp in self.predict_keypoints(x)]

    def predict_inputs(self, x) -> list[np.ndarray]:
        samples = self.surface_samples
        return [samples.points(v) for v in self.predict_meshes(x)]

    def predict_dataset_meshes(self, ds, indices) -> list[np.ndarray]:
        """Envelope mesh vertices (ne, 3) for samples ``indices`` of ``ds``, in the order of ``indices``.

        The start of each solve follows ``poem.eval_start`` (nearest anchor pose by default).
        """
        self._check_fitted()
        idx = check_indices(ds, indices)
        start = self.config.poem.eval_start
        if start != "previous":
            return [self._solve_from_start(kp, start) for kp in self.predict_keypoints(self.inputs(ds, idx))]
        traj = np.asarray(ds.trajectory)[idx]
        order = np.lexsort((np.asarray(ds.timestamp)[idx], traj))
        keypoints = self.predict_keypoints(self.inputs(ds, idx[order]))
        out: list = [None] * len(idx)
        for n, (k, kp) in enumerate(zip(order, keypoints)):
            out[k] = self.mesh_from_keypoints(kp, warm_start=n > 0 and traj[order[n - 1]] == traj[k])
        return out

    # -- anchors -----------------------------------------------------------------------------
    def _select_anchors(self, x) -> None:
        """Farthest-point sample ``poem.eval_anchors`` poses among the predicted key points of ``x``."""
        kp = self.predict_keypoints(x)[:, self.keypoints_used].reshape(len(x), -1)
        rest = np.asarray(self.finger.keypoint_positions)[self.keypoints_used].reshape(-1)
        chosen = [rest]
        d = np.linalg.norm(kp - rest, axis=1)
        for _ in range(min(self.config.poem.eval_anchors, len(kp)) - 1):
            j = int(np.argmax(d))
            chosen.append(kp[j])
            d = np.minimum(d, np.linalg.norm(kp - kp[j], axis=1))
        self.anchor_keypoints = np.asarray(chosen)
        self._anchor_meshes = None

    def _anchor_mesh_list(self) -> np.ndarray:
        if self._anchor_meshes is None:
            base = self.rest_vertices[self.handle_ids[int(self.keypoints_used.sum()):]]
            meshes = []
            for a in self.anchor_keypoints:
                h = np.concatenate([a.reshape(-1, 3), base])
                meshes.append(self.solver.solve(h, max_iters=self.config.poem.anchor_iters, tol=1e-9,
                                                warm_start=False).vertices)
            self._anchor_meshes = np.asarray(meshes)
        return self._anchor_meshes

    def _solve_from_start(self, keypoints, start: str) -> np.ndarray:
        if start == "rest" or self.anchor_keypoints is None:
            return self.mesh_from_keypoints(keypoints, warm_start=False)
        kp = np.asarray(keypoints, np.float64)[self.keypoints_used]
        a = int(np.argmin(np.linalg.norm(self.anchor_keypoints - kp.reshape(-1), axis=1)))
        base = self.rest_vertices[self.handle_ids[len(kp):]]
        return self.solver.solve(np.concatenate([kp, base]), max_iters=self.config.poem.max_iters,
                                 tol=self.config.poem.tol, initial=self._anchor_mesh_list()[a]).vertices

    def predict_clouds(self, ds, indices) -> list[np.ndarray]:
        samples = self.surface_samples
        return [samples.points(v) for v in self.predict_dataset_meshes(ds, indices)]

    # -- checkpoint --------------------------------------------------------------------------
    def _save_weights(self, directory: Path) -> None:
        import torch

        sd = self.regressor.state_dict("keypoints.")
        sd.update({k: torch.as_tensor(v) for k, v in self.input.state().items()})
        sd["keypoints_used"] = torch.as_tensor(self.keypoints_used)
        sd["anchor_keypoints"] = torch.as_tensor(self.anchor_keypoints)
        write_checkpoint(directory, sd)

    def _load_weights(self, directory: Path) -> None:
        sd, path = read_checkpoint(directory)
        self.input = AudioInput(self.config.features)
        self.input.load_state({"background_power": sd["background_power"].numpy()})
        self.regressor = KeypointRegressor(self.input.dim, self.finger.n_keypoints, self.config.poem.mlp)
        self.regressor.load_state_dict(sd, "keypoints.")
        used = sd["keypoints_used"].numpy().astype(bool)
        if used.shape != (self.finger.n_keypoints,):
            raise ValueError(f"{path}: keypoints_used: expected shape ({self.finger.n_keypoints},), got {used.shape}")
        self.keypoints_used = used
        self.anchor_keypoints = sd["anchor_keypoints"].numpy().astype(np.float64)
        if self.anchor_keypoints.ndim != 2 or self.anchor_keypoints.shape[1] != 3 * int(used.sum()):
            raise ValueError(f"{path}: anchor_keypoints: expected shape (a, {3 * int(used.sum())}), "
                             f"got {tuple(self.anchor_keypoints.shape)}")
        self._anchor_meshes = None
        self._solver = None
