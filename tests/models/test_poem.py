import numpy as np
import pytest

from poe.data import PoeDataset
from poe.eval import unidirectional_chamfer
from poe.models import POEM, load

from .conftest import HIDDEN_MARKER, fast_config


@pytest.fixture(scope="module")
def fitted(fitted_poem):
    return fitted_poem


def test_learns_keypoints_and_mesh_beats_rest_shape(fitted):
    ds, model, info = fitted
    test = ds.split["test"]
    kp = model.predict_keypoints(model.inputs(ds, test))
    # the never-seen marker is not a handle and not predicted
    assert not model.keypoints_used[HIDDEN_MARKER] and model.keypoints_used.sum() == 6
    assert np.all(np.isnan(kp[:, HIDDEN_MARKER])) and info["keypoints_used"] == [0, 2, 3, 4, 5, 6]
    assert len(model.handle_ids) == 6 + len(ds.finger.envelope.base_ids)
    vis = ds.keypoint_visible[test]
    err = np.linalg.norm(kp - ds.keypoints[test], axis=2)[vis]
    moved = np.linalg.norm(ds.finger.keypoint_positions - ds.keypoints[test], axis=2)[vis]
    assert err.mean() < 0.35 * moved.mean(), (err.mean(), moved.mean())
    clouds = model.predict_dataset(ds, test)
    assert all(c.shape == (8000, 3) for c in clouds)
    rest = model.surface_samples.points(model.rest_vertices)
    ucd = np.mean([unidirectional_chamfer(ds.cloud(i), c) for i, c in zip(test, clouds)])
    ucd_rest = np.mean([unidirectional_chamfer(ds.cloud(i), rest) for i in test])
    assert ucd < 0.6 * ucd_rest, (ucd, ucd_rest)


def test_mesh_hits_the_handles_and_keeps_the_base(fitted):
    ds, model, _ = fitted
    x = model.inputs(ds, [3])
    kp = model.predict_keypoints(x)[0]
    mesh = model.predict_meshes(x)[0]
    env = ds.finger.envelope  # POE-M deforms the outer envelope
    used = model.keypoints_used
    assert mesh.shape == env.vertices.shape and np.array_equal(model.faces, env.faces)
    np.testing.assert_allclose(mesh[env.keypoint_ids[used]], kp[used], atol=1e-9)
    np.testing.assert_allclose(mesh[env.base_ids], env.vertices[env.base_ids], atol=1e-9)
    np.testing.assert_allclose(model.surface_samples.points(model.predict_dataset(ds, [3], output="mesh")[0]),
                               model.predict_dataset(ds, [3])[0], atol=1e-9)


def test_predictions_do_not_depend_on_the_request_order(fitted):
    ds, model, _ = fitted
    idx = ds.split["test"][:6]
    a = model.predict_dataset(ds, idx)
    b = model.predict_dataset(ds, idx[::-1])[::-1]
    for p, q in zip(a, b):
        np.testing.assert_array_equal(p, q)
    # the start of the solver changes the result only by its convergence error (<< 1 mm)
    for start in ("rest", "previous"):
        model.config.poem.eval_start = start
        try:
            c = model.predict_dataset(ds, idx)
        finally:
            model.config.poem.eval_start = "anchor"
        for p, q in zip(a, c):
            assert np.abs(p - q).max() < 0.3, start


def test_anchor_start_is_close_to_the_converged_mesh(fitted):
    ds, model, _ = fitted
    assert model.anchor_keypoints.shape == (model.config.poem.eval_anchors, 3 * int(model.keypoints_used.sum()))
    idx = ds.split["test"][:5]
    meshes = model.predict_dataset(ds, idx, output="mesh")
    for kp, mesh in zip(model.predict_keypoints(model.inputs(ds, idx)), meshes):
        used = model.keypoints_used
        base = model.rest_vertices[model.handle_ids[used.sum():]]
        ref = model.solver.solve(np.concatenate([kp[used], base]), max_iters=600, tol=1e-10, warm_start=False)
        err = np.linalg.norm(mesh - ref.vertices, axis=1)
        assert err.mean() < 0.05 and err.max() < 0.25, (err.mean(), err.max())


def test_save_load_identical(fitted, tmp_path):
    ds, model, _ = fitted
    model.save(tmp_path / "poem")
    back = load(tmp_path / "poem")
    assert isinstance(back, POEM)
    x = model.inputs(ds, ds.split["test"])
    np.testing.assert_array_equal(back.keypoints_used, model.keypoints_used)
    np.testing.assert_array_equal(back.predict_keypoints(x), model.predict_keypoints(x))
    np.testing.assert_array_equal(back.predict_dataset(ds, [1])[0], model.predict_dataset(ds, [1])[0])
    np.testing.assert_array_equal(back.inputs(ds, [0, 5]), model.inputs(ds, [0, 5]))


def test_errors(fitted, no_keypoints):
    ds, model, _ = fitted
    with pytest.raises(ValueError, match=r"inputs: expected shape \(k, 504\), got \(1, 420\)"):
        model.predict_keypoints(np.zeros((1, 420)))
    with pytest.raises(ValueError, match=r"keypoints: expected shape \(7, 3\)"):
        model.mesh_from_keypoints(np.zeros((6, 3)))
    with PoeDataset(no_keypoints) as bare:
        fresh = POEM(fast_config("poem"), bare.finger)
        with pytest.raises(ValueError, match="has no visible key points"):
            fresh.fit(bare, bare.split["train"], bare.split["test"])


def test_mic_subset_changes_the_input_dimension(learnable):
    path, _ = learnable
    cfg = fast_config("poem", epochs=2)
    cfg.features.mics = (1, 2, 3, 4, 5)
    with PoeDataset(path) as ds:
        model = POEM(cfg, ds.finger)
        model.fit(ds, ds.split["train"][:30], ds.split["train"][30:])
        assert model.input_dim == 5 * 84
        full = np.asarray(POEM(fast_config("poem"), ds.finger).input.fit(ds)(ds, [0, 1]))
        np.testing.assert_allclose(model.inputs(ds, [0, 1]), full[:, 84:], rtol=1e-5, atol=1e-5)
