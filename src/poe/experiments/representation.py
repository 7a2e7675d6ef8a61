"""Every Table I row scored as the same number of points, and each row's floor.

The unidirectional Chamfer distance (observed -> predicted) rewards dense predictions: a
perfect shape given as few points scores worse than the same shape given as many. Table I
therefore renders every method's output as exactly ``n_points`` points (``table1.n_points``,
6,000 by default; ``None``: each method's native output), and reports for each row its
**floor**: the score of a perfect prediction in that row's representation, i.e. the ground
truth rendered exactly as that method renders its output. The three representations:

- ``"envelope"`` (POE-M): ``n`` seeded area samples (seed 0) of the outer wall and tip of the
  deformed envelope (:class:`poe.models.surface_samples.SurfaceSamples`, as ``POEM.surface_samples``);
  ground truth: the same barycentric samples on the true mesh's envelope;
- ``"prototype"`` (POE-DeepSoRo): ``n`` points decoded from an ``n``-point prototype (area samples of
  the rest finger's outer surface, seed 0, :func:`poe.models.deepsoro.prototype_cloud`); ground
  truth: the prototype's barycentric samples on the true mesh;
- ``"camera"`` (the KNNs): the retrieved training sample's observed cloud, resampled to ``n``
  points (:func:`poe.eval.resample_cloud`); ground truth: another observation of the true mesh by
  the dataset's twin camera (``ds.attrs["config"]["camera"]``, independent noise, seeded; the probe
  is not drawn, its first-touch pose is not stored), resampled the same way.

Floors need ground-truth meshes and, for ``"camera"``, the twin's camera config: datasets
without them (collected on the robot) have no floors (``None``).
"""

from __future__ import annotations

import logging

import numpy as np

from ..eval import evaluate_predictions, resample_cloud

logger = logging.getLogger(__name__)

__all__ = ["representation_of", "predict_points", "GroundTruthRenderer", "row_floors", "floor_curve"]

_KIND_REPRESENTATION = {"position_knn": "camera", "poe_knn": "camera", "deepsoro": "prototype", "poem": "envelope"}


def representation_of(model) -> str:
    """``"envelope"``, ``"prototype"`` or ``"camera"`` for a fitted shape model (by its ``kind``)."""
    kind = getattr(model, "kind", None)
    if kind not in _KIND_REPRESENTATION:
        raise ValueError(f"model: expected one of the kinds {sorted(_KIND_REPRESENTATION)}, got {kind!r}")
    return _KIND_REPRESENTATION[kind]


def _native_points(model) -> int | None:
    rep = representation_of(model)
    if rep == "envelope":
        return int(model.config.poem.surface_points)
    if rep == "prototype":
        return int(model.config.deepsoro.prototype_points)
    return None  # the stored cloud as it is


def predict_points(model, ds, indices, n_points: int | None) -> list[np.ndarray]:
    """Predicted clouds of samples ``indices``: list of (n_points, 3) float arrays (mm), each model
    rendering its own output (``model.predict_dataset(ds, indices, n_points=...)``)."""
    return list(model.predict_dataset(ds, np.asarray(indices, np.int64), n_points=n_points))


def _envelope_samples(finger, n: int, *, outer: bool = True):
    from ..models.surface_samples import SurfaceSamples, envelope_outer_face_mask

    env = finger.envelope
    return SurfaceSamples(env.vertices, env.faces, int(n), seed=0, face_mask=envelope_outer_face_mask(env) if outer else None)


class GroundTruthRenderer:
    """The true shape of dataset samples rendered as each representation renders a prediction.

    Parameters
    ----------
    ds : PoeDataset
        With ground-truth meshes (``ds.has_mesh``).
    seed : int
        Seeds the camera's noise (``[seed, sample index]``) and the resampling.
    """

    def __init__(self, ds, *, seed: int = 0):
        if not ds.has_mesh:
            raise ValueError(f"{getattr(ds, 'path', 'dataset')}: floors need ground-truth meshes "
                             "('samples/mesh_vertices'), which only simulated datasets have")
        self.ds, self.finger, self.seed = ds, ds.finger, int(seed)
        self._samplers: dict = {}
        self._camera = None

    def _sampler(self, rep: str, n: int, outer: bool = True):
        key = (rep, n, outer)
        if key not in self._samplers:
            from ..models.surface_samples import SurfaceSamples

            if rep == "envelope":
                self._samplers[key] = _envelope_samples(self.finger, n, outer=outer)
            else:  # the DeepSoRo prototype's samples (prototype_cloud's construction)
                f = self.finger
                self._samplers[key] = SurfaceSamples(f.vertices, f.faces, n, seed=0, face_mask=f.outer_face_mask())
        return self._samplers[key]

    def camera(self):
        """The twin's :class:`poe.sim.camera.VirtualCamera` from the dataset's stored sim config."""
        if self._camera is None:
            from ..config import config_from_dict
            from ..sim.camera import VirtualCamera
            from ..sim.config import TwinCameraConfig

            sim = self.ds.attrs.get("config")
            if not isinstance(sim, dict) or "camera" not in sim:
                raise ValueError(f"{getattr(self.ds, 'path', 'dataset')}: no twin camera config in the dataset's "
                                 "attrs ('config' -> 'camera'); camera floors need one")
            self._camera = VirtualCamera(config_from_dict(TwinCameraConfig, sim["camera"]), self.finger.faces)
        return self._camera

    def render(self, rep: str, i: int, n_points: int | None, *, outer: bool = True) -> np.ndarray:
        """The true shape of sample ``i`` in representation ``rep`` as ``n_points`` points
        (``None``: the representation's native count, given for envelope/prototype by ``n_points``
        being resolved by the caller; camera: the observation as it is)."""
        V = np.asarray(self.ds.mesh_vertices(int(i)), np.float64)
        if rep == "camera":
            rng = np.random.default_rng([self.seed, 7, int(i)])
            cloud, _, _ = self.camera().observe(V, np.asarray(self.finger.keypoint_ids), rng)
            return cloud.astype(np.float64) if n_points is None else resample_cloud(cloud, n_points, seed=int(i))
        if n_points is None:
            raise ValueError(f"n_points: required for the {rep!r} representation")
        if rep == "envelope":
            return self._sampler(rep, n_points, outer).points(self.finger.envelope.from_full(V))
        if rep == "prototype":
            return self._sampler(rep, n_points).points(V)
        raise ValueError(f"rep: expected 'envelope', 'prototype' or 'camera', got {rep!r}")


def row_floors(renderer: GroundTruthRenderer | None, model, indices, observed, n_points: int | None,
               cache: dict) -> np.ndarray | None:
    """Per-sample floors (k,) of ``model``'s row: Chamfer of each observed cloud to its true shape
    rendered in the model's representation; ``None`` without a renderer. ``cache`` (a dict kept
    across rows) shares the floors of rows with the same representation and point count."""
    if renderer is None:
        return None
    rep = representation_of(model)
    n = n_points if n_points is not None else _native_points(model)
    outer = rep != "envelope" or model.config.poem.surface == "outer"
    key = (rep, n, outer)
    if key not in cache:
        try:
            truth = [renderer.render(rep, int(i), n, outer=outer) for i in indices]
        except (ValueError, ImportError) as exc:
            logger.warning("no floor for the %s representation: %s", rep, exc)
            cache[key] = None
        else:
            cache[key] = evaluate_predictions(observed, truth)
    return cache[key]


def floor_curve(ds, indices, counts, *, seed: int = 0) -> dict[str, list[float]]:
    """Mean floor of each representation (envelope, prototype, camera) over samples ``indices``
    for each point count in ``counts``: how the choice of ``table1.n_points`` was made."""
    renderer = GroundTruthRenderer(ds, seed=seed)
    observed = ds.clouds(indices)
    out: dict[str, list[float]] = {}
    for rep in ("envelope", "prototype", "camera"):
        out[rep] = [float(evaluate_predictions(observed, [renderer.render(rep, int(i), int(n)) for i in indices]).mean())
                    for n in counts]
    return out


if __name__ == "__main__":  # python -m poe.experiments.representation DATASET.h5 [N ...]
    import sys

    from ..data import PoeDataset

    counts = [int(a) for a in sys.argv[2:]] or [1000, 2000, 4000, 6000, 8000, 12000]
    with PoeDataset(sys.argv[1]) as ds:
        curve = floor_curve(ds, ds.split["test"], counts)
    print("| N | " + " | ".join(curve) + " | spread |")
    print("|---:|" + "---:|" * (len(curve) + 1))
    for k, n in enumerate(counts):
        vals = [curve[rep][k] for rep in curve]
        print(f"| {n} | " + " | ".join(f"{v:.3f}" for v in vals) + f" | {max(vals) - min(vals):.3f} |")
