"""Raw audio (plus the start-up background) -> the finger's shape, in one call."""

from __future__ import annotations

import logging

import numpy as np

from .base import ShapeModel

logger = logging.getLogger(__name__)

__all__ = ["Proprioceptor"]


class Proprioceptor:
    """An acoustic shape estimator ready for live use.

    Parameters
    ----------
    model : ShapeModel
        A fitted acoustic model (POE-KNN, POE-DeepSoRo or POE-M).
    background : (n_mics, n_bg) int16 or float, optional
        The background recording of this session (1.0 s at start-up); ``None`` uses the
        background spectrum of the training dataset stored in the checkpoint.
    sr : int, optional
        Sample rate of ``background`` and the clips (must match the model's features).

    Examples
    --------
    >>> p = Proprioceptor.from_run("runs/poem", background=bg, sr=16000)
    >>> cloud = p(clip)            # (P, 3) mm, clip (6, 4000)
    >>> mesh = p.mesh(clip)        # (n, 3) mm, POE-M only; faces: p.faces
    """

    def __init__(self, model: ShapeModel, background=None, sr: int | None = None):
        if not isinstance(model, ShapeModel) or not model.fitted:
            raise ValueError("model: expected a fitted poe ShapeModel")
        if getattr(model.input, "kind", "") != "audio":
            raise ValueError(f"model: {type(model).__name__} does not take audio input (it uses "
                             f"{getattr(model.input, 'kind', '?')}); use an acoustic model")
        self.model = model
        self.extractor = model.input.extractor(background, sr)

    @classmethod
    def from_run(cls, run_dir, background=None, sr: int | None = None) -> "Proprioceptor":
        """Load the model of ``run_dir`` (see :func:`poe.models.load`)."""
        from . import load

        return cls(load(run_dir), background, sr)

    @property
    def faces(self) -> np.ndarray:
        """(m, 3) int64 triangles of :meth:`mesh` (POE-M's envelope mesh)."""
        self._require_mesh()
        return np.asarray(self.model.faces)

    def features(self, clip) -> np.ndarray:
        """(dim,) float64 feature vector of a raw clip (n_mics, samples)."""
        return self.extractor.transform(clip)

    def __call__(self, clip) -> np.ndarray:
        """Predicted point cloud (P, 3) float mm of one raw clip (n_mics, samples).

        POE-M: the fixed surface samples of :meth:`mesh`.
        """
        if hasattr(self.model, "predict_meshes"):
            return self.model.surface_samples.points(self.mesh(clip))
        return self.model.predict_inputs(self.features(clip)[None])[0]

    def keypoints(self, clip) -> np.ndarray:
        """Predicted key points (7, 3) mm (POE-M only)."""
        self._require_mesh()
        return self.model.predict_keypoints(self.features(clip)[None])[0]

    def mesh(self, clip) -> np.ndarray:
        """Deformed mesh vertices (n, 3) float64 mm (POE-M only).

        Warm-started from the previous call with ``poem.stream_max_iters`` iterations, so
        consecutive frames of a stream refine the solution as the finger moves.
        """
        self._require_mesh()
        poem = self.model.config.poem
        return self.model.predict_meshes(self.features(clip)[None], max_iters=poem.stream_max_iters)[0]

    def _require_mesh(self) -> None:
        if not hasattr(self.model, "predict_meshes"):
            raise ValueError(f"{type(self.model).__name__} predicts point clouds only; meshes need POE-M")
