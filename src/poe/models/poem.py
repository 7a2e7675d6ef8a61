"""POE-M: acoustic features -> key points (MLP) -> full watertight mesh (smoothed ARAP).

At inference the seven predicted key points and the fixed base vertices are the handles of
:class:`poe.arap.SmoothedARAP` (through :class:`~poe.models.keypoint_mesher.KeypointMesher`, the one
key-points-to-mesh component, :attr:`POEM.mesher`) on the finger's rest *envelope* (:attr:`poe.finger.Finger.envelope`:
the outer wall and tip closed by the base disk, a watertight mesh; the cavity wall of the full
mesh is left out because surface ARAP driven by outside key points could not move it). lam is
5e-4. The prediction compared with an observed cloud is the deformed mesh *surface*:
``poem.surface_points`` (8,000) points drawn once, deterministically (seed 0), area-weighted on
the outer wall and tip faces of the rest envelope, mapped through the deformed vertices with
fixed barycentric coordinates (:class:`~poe.models.surface_samples.SurfaceSamples`). The mesh
vertices themselves are available from :meth:`POEM.predict_meshes` and
``predict_dataset(ds, indices, output="mesh")`` (faces: :attr:`POEM.faces`). Every call is a pure
function of its inputs; streaming with warm starts is :meth:`poe.models.Proprioceptor.stream`.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from .base import ShapeModel, _deprecated, read_checkpoint, write_checkpoint
from .inputs import AudioInput, check_indices, keypoint_targets
from .keypoint_mesher import KeypointMesher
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
        self.regressor = self.make_regressor()
        self.keypoints_used = np.ones(finger.n_keypoints, bool)
        self.anchor_keypoints = None  # (a, 3 * used) anchor poses for eval_start="anchor"
        self._mesher = None
        self._samples: dict[int, SurfaceSamples] = {}

    def make_regressor(self) -> KeypointRegressor:
        """A new (untrained) key-point regressor for this model's inputs and ``poem`` settings."""
        return KeypointRegressor(self.input.dim, self.finger.n_keypoints, self.config.poem.mlp,
                                 n_groups=len(self.input.config.mic_indices), mic_dropout=self.config.poem.mic_dropout)

    @property
    def handles_dead_mics(self) -> bool:
        """True when the key-point MLP was trained with microphone dropout (``poem.mic_dropout > 0``)."""
        return self.regressor.masked

    def dead_mics(self, x) -> np.ndarray:
        """(k, n_mics) bool: microphones whose features in ``x`` (k, input_dim) are, averaged over
        their bins, more than ``-poem.dead_mic_db`` dB below the background (a dead or unplugged mic).
        Features not in dB (``features.db=False``) are never judged (all False)."""
        x = self.check_inputs(x)
        blocks = x.reshape(len(x), len(self.input.config.mic_indices), -1)
        if not self.input.config.db:
            return np.zeros(blocks.shape[:2], bool)
        return blocks.mean(axis=2) < self.config.poem.dead_mic_db

    # -- geometry helpers --------------------------------------------------------------------
    @property
    def mesher(self) -> KeypointMesher:
        """The :class:`KeypointMesher` (key points -> envelope mesh) of this model, built on first use."""
        if self._mesher is None:
            p = self.config.poem
            self._mesher = KeypointMesher(self.finger, self.keypoints_used, lam=p.lam, max_iters=p.max_iters,
                                          tol=p.tol, anchors=self.anchor_keypoints, anchor_iters=p.anchor_iters)
        return self._mesher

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
        """(h,) int64 ARAP handles (envelope vertex ids): the used key points, then the base."""
        return self.mesher.handle_ids

    @property
    def solver(self):
        """The factorised :class:`poe.arap.SmoothedARAP` of the rest envelope (``mesher.solver``)."""
        return self.mesher.solver

    def surface_samples_of(self, n_points: int | None = None) -> SurfaceSamples:
        """Fixed seeded surface samples (``n_points``, default ``poem.surface_points``) of the envelope."""
        n = self.config.poem.surface_points if n_points is None else int(n_points)
        if n not in self._samples:
            env = self.finger.envelope
            mask = envelope_outer_face_mask(env) if self.config.poem.surface == "outer" else None
            self._samples[n] = SurfaceSamples(env.vertices, env.faces, n, seed=0, face_mask=mask)
        return self._samples[n]

    @property
    def surface_samples(self) -> SurfaceSamples:
        """The fixed surface samples used as POE-M's predicted cloud (``poem.surface_points``)."""
        return self.surface_samples_of(None)

    # -- training ----------------------------------------------------------------------------
    def fit(self, ds, fit_indices, val_indices, *, metrics=None) -> dict:
        """Train the key-point MLP, early-stopping on validation.

        ``poem.supervision``: ``"markers"`` (the paper): masked MSE on marker displacements;
        ``"e2e"``: that loss plus ``poem.cloud_weight`` times the unidirectional Chamfer loss from
        the observed clouds to the ARAP-deformed surface, back-propagated through
        :class:`~poe.nn.arap_layer.ARAPLayer`; ``"markerless"``: the cloud loss alone (the
        dataset's ``keypoints`` are never read). See :mod:`poe.models.poem_e2e`.
        """
        fit_idx = check_indices(ds, fit_indices)
        val_idx = check_indices(ds, val_indices)
        self.finger = ds.finger
        if self.config.poem.supervision != "markers":
            from .poem_e2e import fit_cloud_supervised

            return fit_cloud_supervised(self, ds, fit_idx, val_idx, metrics=metrics)
        disp, vis = keypoint_targets(ds, fit_idx)  # raises for a dataset without key points
        if len(val_idx) and ds.keypoint_visible[val_idx].any():
            dv, vv = keypoint_targets(ds, val_idx)
        else:  # no validation markers: the validation loss is 0 and training runs its epochs
            dv = np.zeros((len(val_idx), self.finger.n_keypoints, 3), np.float32)
            vv = np.zeros((len(val_idx), self.finger.n_keypoints), bool)
        share = vis.mean(axis=0)
        self.begin_fit(ds, share >= max(self.config.poem.min_visible_fraction, 1e-12))
        if not self.keypoints_used.all():
            logger.warning("POE-M: key point(s) %s visible in fewer than %.1f%% of the training samples; they are "
                           "not ARAP handles", np.flatnonzero(~self.keypoints_used).tolist(),
                           100 * self.config.poem.min_visible_fraction)
        x, xv = self.input(ds, fit_idx), self.input(ds, val_idx)
        init = self.config.init
        if init.from_run is not None:
            from .transfer import start_from_run

            start_from_run(self, init)
        info = self.regressor.fit(x, disp, vis, xv, dv, vv, self.config.train, metrics=metrics,
                                  refit_normalization=init.from_run is None or not init.keep_normalization,
                                  keep_start=init.from_run is not None and init.keep_start)
        self.finish_fit(x)
        if init.from_run is not None:
            info["init_from_run"], info["init_freeze"] = str(init.from_run), init.freeze
        info["keypoints_used"] = np.flatnonzero(self.keypoints_used).tolist()
        info["keypoint_visible_share"] = [round(float(v), 4) for v in share]
        return info

    def begin_fit(self, ds, keypoints_used) -> None:
        """The start of every training (markers, e2e, markerless): the input builder fitted on ``ds``,
        a new key-point regressor initialised from ``torch.manual_seed(train.seed)`` (the same
        network whatever ran before), the ARAP handles ``keypoints_used`` (7,) bool; the mesher is
        rebuilt on next use."""
        import torch

        self.finger = ds.finger
        self.input.fit(ds)
        self.config.features = self.input.config  # the model's own copy of the config
        torch.manual_seed(self.config.train.seed)
        self.regressor = self.make_regressor()
        self.keypoints_used = np.asarray(keypoints_used, bool).copy()
        self._mesher = None

    def finish_fit(self, x) -> None:
        """The end of every training: mark fitted, choose the anchors among the predictions of the
        training features ``x`` (k, input_dim)."""
        self.fitted = True
        self._select_anchors(x)

    # -- inference ---------------------------------------------------------------------------
    def predict_keypoints(self, x, *, dead=None) -> np.ndarray:
        """Key-point positions (k, 7, 3) float64 mm for features ``x`` (k, input_dim).

        Key points that are not handles (never seen in training, see ``keypoints_used``) are NaN.
        ``dead`` (k, n_mics) or (n_mics,) bool leaves microphones out; by default a model trained
        with microphone dropout leaves out the microphones :meth:`dead_mics` finds in ``x`` (a model
        trained without it uses every microphone as it is).
        """
        self._check_fitted()
        x = self.check_inputs(x)
        if dead is None and self.handles_dead_mics:
            dead = self.dead_mics(x)
            if dead.any():
                logger.debug("POE-M: leaving out dead microphone(s) %s", sorted(set(np.nonzero(dead)[1].tolist())))
        kp = np.asarray(self.finger.keypoint_positions)[None] + self.regressor.predict(x, dead)
        kp[:, ~self.keypoints_used] = np.nan
        return kp

    def mesh_from_keypoints(self, keypoints, *, start: str | None = None, initial=None,
                            max_iters: int | None = None, warm_start: bool | None = None) -> np.ndarray:
        """Envelope mesh (ne, 3) float64 for key points (7, 3): :meth:`KeypointMesher.mesh` of :attr:`mesher`.

        ``start`` defaults to ``poem.eval_start`` (``"previous"`` means "rest" for a single call);
        ``initial`` (ne, 3) starts from given vertices. ``warm_start`` is deprecated (a single call
        never depends on earlier calls; stream with :meth:`Proprioceptor.stream`).
        """
        if warm_start is not None:
            _deprecated("POEM.mesh_from_keypoints(warm_start=...)", "initial=previous_mesh or Proprioceptor.stream()")
        return self.mesher.mesh(keypoints, start=self.start_mode(start), initial=initial, max_iters=max_iters)

    def start_mode(self, start: str | None = None) -> str:
        """Where a mesh fit starts without a previous frame: ``start`` or ``poem.eval_start``
        ("previous" has no previous mesh here, so it starts from the rest pose)."""
        start = self.config.poem.eval_start if start is None else start
        return "rest" if start == "previous" else start

    def predict_meshes(self, x, *, max_iters: int | None = None) -> list[np.ndarray]:
        """Deformed envelope vertices (ne, 3) float64 for each row of features ``x`` (k, input_dim).

        Each row starts from ``poem.eval_start`` ("anchor": the nearest anchor's mesh; "rest"), so a
        row's mesh does not depend on the other rows; with ``"previous"`` each row starts from the
        previous row's mesh (the rows are taken as consecutive frames).
        """
        meshes, prev = [], None
        chain = self.config.poem.eval_start == "previous"
        for kp in self.predict_keypoints(x):
            prev = self.mesher.mesh(kp, start=self.start_mode(), initial=prev if chain else None, max_iters=max_iters)
            meshes.append(prev)
        return meshes

    def _predict(self, x, n_points):
        samples = self.surface_samples_of(n_points)
        return [samples.points(v) for v in self.predict_meshes(x)]

    def _predict_dataset(self, ds, idx, output, n_points):
        if self.config.poem.eval_start != "previous":
            return super()._predict_dataset(ds, idx, output, n_points)
        meshes = self._trajectory_meshes(ds, idx)
        if output == "mesh":
            return meshes
        samples = self.surface_samples_of(n_points)
        return [samples.points(v) for v in meshes]

    def _trajectory_meshes(self, ds, idx) -> list[np.ndarray]:
        """``eval_start="previous"``: in (trajectory, timestamp) order, each sample from the previous one."""
        traj = np.asarray(ds.trajectory)[idx]
        order = np.lexsort((np.asarray(ds.timestamp)[idx], traj))
        keypoints = self.predict_keypoints(self.inputs(ds, idx[order]))
        out: list = [None] * len(idx)
        prev = None
        for n, (k, kp) in enumerate(zip(order, keypoints)):
            same = n > 0 and traj[order[n - 1]] == traj[k]
            prev = self.mesher.mesh(kp, start="rest", initial=prev if same else None)
            out[k] = prev
        return out

    def predict_dataset_meshes(self, ds, indices) -> list[np.ndarray]:
        """Deprecated: ``predict_dataset(ds, indices, output="mesh")``."""
        _deprecated("POEM.predict_dataset_meshes(ds, indices)", 'predict_dataset(ds, indices, output="mesh")')
        return self.predict_dataset(ds, indices, output="mesh")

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
        self._mesher = None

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
        self.input.load_state(sd)
        self.regressor = self.make_regressor()
        self.regressor.load_state_dict(sd, "keypoints.")
        used = sd["keypoints_used"].numpy().astype(bool)
        if used.shape != (self.finger.n_keypoints,):
            raise ValueError(f"{path}: keypoints_used: expected shape ({self.finger.n_keypoints},), got {used.shape}")
        self.keypoints_used = used
        self.anchor_keypoints = sd["anchor_keypoints"].numpy().astype(np.float64)
        if self.anchor_keypoints.ndim != 2 or self.anchor_keypoints.shape[1] != 3 * int(used.sum()):
            raise ValueError(f"{path}: anchor_keypoints: expected shape (a, {3 * int(used.sum())}), "
                             f"got {tuple(self.anchor_keypoints.shape)}")
        self._mesher = None
