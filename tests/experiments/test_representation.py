"""Floors: the ground truth rendered as each method renders its output; a perfect prediction scores its floor."""

import numpy as np
import pytest

from poe.config import config_to_dict, load_config
from poe.data import DatasetWriter, PoeDataset, Sample
from poe.eval import evaluate_predictions, unidirectional_chamfer
from poe.experiments.representation import GroundTruthRenderer, predict_points, representation_of, row_floors


@pytest.fixture
def rest_dataset(tmp_path, finger):
    """Six samples whose true shape is the rest finger (shifted by 0.1 mm * i in x), noisy observed clouds,
    and the twin's camera config in the attrs."""
    from poe.sim import config as sim_config

    CameraConfig = getattr(sim_config, "TwinCameraConfig", None) or sim_config.CameraConfig
    path = tmp_path / "rest.h5"
    rng = np.random.default_rng(0)
    with DatasetWriter(path, finger=finger, sr=16000, background=rng.normal(0, 300, (6, 1600)).astype(np.int16),
                       attrs={"config": {"camera": config_to_dict(CameraConfig())}}) as w:
        for i in range(6):
            V = finger.vertices + [0.1 * i, 0.0, 0.0]
            cloud = V[finger.outer_ids][::3] + rng.normal(scale=0.2, size=(len(finger.outer_ids[::3]), 3))
            w.append(Sample(audio=rng.normal(0, 1000, (6, 400)).astype(np.int16), servo_positions=[2048, 2048],
                            keypoints=V[finger.keypoint_ids], keypoint_visible=np.ones(7, bool), cloud=cloud,
                            mesh_vertices=V, contact=i % 2 == 0))
    return path


def test_surface_renderings_are_the_models_own_samples(rest_dataset, finger):
    from poe.models import POEM
    from poe.models.config import RunConfig
    from poe.models.deepsoro import prototype_cloud

    poem = POEM(load_config(RunConfig, "configs/poem.yaml"), finger)
    with PoeDataset(rest_dataset) as ds:
        r = GroundTruthRenderer(ds)
        for n in (500, 3000):
            shift = np.array([0.3, 0.0, 0.0])                       # sample 3
            np.testing.assert_allclose(r.render("prototype", 3, n), prototype_cloud(finger, n) + shift, atol=1e-5)
            if hasattr(poem, "surface_samples_of"):
                samples = poem.surface_samples_of(n)
            else:
                poem.config.poem.surface_points = n
                poem._samples = None
                samples = poem.surface_samples
            expected = samples.points(finger.envelope.vertices) + shift
            np.testing.assert_allclose(r.render("envelope", 3, n), expected, atol=1e-5)


def test_perfect_deepsoro_scores_its_floor(rest_dataset, finger):
    """An untrained DeepSoRo whose fold outputs zero predicts its prototype: on rest-shaped samples it is
    a perfect prediction, and its score is the DeepSoRo row's floor."""
    import torch

    from poe.models import POEDeepSoRo
    from poe.models.config import RunConfig

    model = POEDeepSoRo(load_config(RunConfig, "configs/deepsoro.yaml"), finger)
    with torch.no_grad():
        last = [m for m in model.net.fold.modules() if isinstance(m, torch.nn.Linear)][-1]
        last.weight.zero_()
        last.bias.zero_()
    with PoeDataset(rest_dataset) as ds:
        model.input.fit(ds)
        model.fitted = True
        idx = np.array([0])                                       # sample 0: exactly the rest shape
        observed = ds.clouds(idx)
        pred = predict_points(model, ds, idx, 2000)
        assert pred[0].shape == (2000, 3)
        floors = row_floors(GroundTruthRenderer(ds), model, idx, observed, 2000, {})
        assert evaluate_predictions(observed, pred) == pytest.approx(floors, abs=1e-4)
        assert representation_of(model) == "prototype"


def test_camera_rendering_is_an_observation_of_the_true_shape(rest_dataset, finger):
    from poe.models.surface_samples import SurfaceSamples

    with PoeDataset(rest_dataset) as ds:
        r = GroundTruthRenderer(ds, seed=1)
        raw = r.render("camera", 2, None)
        cloud = r.render("camera", 2, 3000)
        again = GroundTruthRenderer(ds, seed=1).render("camera", 2, 3000)
        dense = SurfaceSamples(finger.vertices, finger.faces, 100_000, face_mask=finger.outer_face_mask())
        truth = dense.points(ds.mesh_vertices(2))
    assert cloud.shape == (3000, 3) and 200 < len(raw) <= 2000        # CameraConfig().n_points = 2000
    np.testing.assert_array_equal(cloud, again)                        # seeded
    if len(raw) <= 3000:
        np.testing.assert_allclose(cloud[: len(raw)], raw)             # every observed point kept
    assert unidirectional_chamfer(raw, truth) < 0.5                   # on the surface, up to the camera noise
    eye = np.array([-230.0, -330.0, 90.0])                             # only the camera's side is seen
    assert np.mean(np.linalg.norm(raw - eye, axis=1)) < np.mean(np.linalg.norm(truth - eye, axis=1))


def test_no_floors_without_meshes(synthetic_dataset, tmp_path, finger):
    from tests.conftest import make_synthetic_dataset

    path = tmp_path / "nomesh.h5"
    make_synthetic_dataset(path, finger, n=5, mesh=False)
    with PoeDataset(path) as ds:
        with pytest.raises(ValueError, match="floors need ground-truth meshes"):
            GroundTruthRenderer(ds)
    assert row_floors(None, object(), [0], [np.zeros((1, 3))], 10, {}) is None
