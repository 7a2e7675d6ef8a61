"""The inference pipeline: stateless single calls, opt-in streams with reset, one key-point mesher."""

import copy
import warnings

import numpy as np
import pytest

from poe.arap import SmoothedARAP
from poe.config import config_to_dict
from poe.models import POEKNN, POEM, KeypointMesher, MeshModel, Proprioceptor, RunConfig

from .conftest import fast_config


@pytest.fixture(scope="module")
def prop(fitted_poem):
    ds, model, _ = fitted_poem
    return ds, model, Proprioceptor(model, ds.background, sr=ds.sr)


def test_same_clip_same_mesh_whatever_came_before(prop):
    ds, model, p = prop
    clip = ds.audio(int(ds.split["test"][0]))
    first = p.mesh(clip)
    for other in ds.split["test"][1:4]:  # other clips in between must not change the answer
        p.mesh(ds.audio(int(other)))
        p(ds.audio(int(other)))
    np.testing.assert_array_equal(p.mesh(clip), first)
    # and it is the dataset-level prediction of that sample (same start, same iterations)
    np.testing.assert_array_equal(first, model.predict_dataset(ds, ds.split["test"][:1], output="mesh")[0])
    np.testing.assert_array_equal(p(clip), model.predict_dataset(ds, ds.split["test"][:1])[0])


def test_stream_reset_restores_the_cold_result(prop):
    ds, model, p = prop
    clips = [ds.audio(int(i)) for i in ds.split["test"][:3]]
    stream = p.stream()
    cold = stream.mesh(clips[0])
    np.testing.assert_array_equal(cold, p.mesh(clips[0]))  # the first frame is a single call
    warm = [stream.mesh(c) for c in clips[1:]]
    assert stream.frames == 3 and stream.previous is warm[-1]
    # a warm-started frame is a different solve (fewer iterations, another start)
    assert np.abs(stream.mesh(clips[0]) - cold).max() > 0
    np.testing.assert_array_equal(p.mesh(clips[0]), cold)  # a stream's state never reaches single calls
    assert stream.solver is not model.mesher.solver
    stream.warm_up()  # the anchor meshes are solved; results do not change
    assert model.mesher._anchor_meshes is not None
    np.testing.assert_array_equal(p.mesh(clips[0]), cold)
    stream.reset()
    assert stream.previous is None and stream.frames == 0
    np.testing.assert_array_equal(stream.mesh(clips[0]), cold)


def test_stream_extrapolation_reaches_the_solver(prop):
    """ShapeStream(extrapolation=...) is the solver's warm start with that extrapolation (oracle: a
    fork of the model's solver driven by hand with the same key points); damped differs from linear."""
    ds, model, p = prop
    clips = [ds.audio(int(i)) for i in ds.split["test"][:5]]
    kps = [model.predict_keypoints(p.features(c)[None])[0] for c in clips]
    out = {}
    for mode in ("linear", "damped"):
        stream = p.stream(extrapolation=mode)
        got = [stream.shape_from_keypoints(k) for k in kps]
        solver = model.mesher.solver.fork()
        m = model.mesher
        first = m.anchor_meshes()[m.nearest_anchor(kps[0])] if model.start_mode() == "anchor" and m.anchors is not None else None
        want = [solver.solve(m.handle_positions(kps[0]), max_iters=m.max_iters, tol=m.tol, initial=first).vertices]
        want += [solver.solve(m.handle_positions(k), max_iters=model.config.poem.stream_max_iters, tol=m.tol,
                              warm_start=True, extrapolation=mode).vertices for k in kps[1:]]
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
        out[mode] = got
    assert np.abs(out["damped"][-1] - out["linear"][-1]).max() > 1e-9
    with pytest.raises(ValueError, match=r"extrapolation: expected one of \['linear', 'damped', 'none'\], got 'x'"):
        p.stream(extrapolation="x")


def test_streams_together_equal_streams_one_by_one(prop):
    """shapes_from_keypoints: streams forked from one solver (ShapeStream(solver=...)) give, frame by
    frame, the meshes and states of the same streams stepped one by one (oracle), their frame counts
    and CPU accounting kept; a cold frame among them (after a reset) is solved on its own."""
    from poe.models.proprioceptor import ShapeStream
    from poe.models.stream_group import shapes_from_keypoints

    ds, model, p = prop
    clips = [ds.audio(int(i)) for i in ds.split["test"][:6]]
    kps = [model.predict_keypoints(p.features(c)[None])[0] for c in clips]
    shared = model.mesher.solver.fork()
    together = [ShapeStream(p, solver=shared, extrapolation="damped") for _ in range(2)] + [p.stream(extrapolation="damped")]
    alone = [p.stream(extrapolation="damped") for _ in range(3)]
    for t in range(4):
        frame = [kps[t], kps[t + 1], kps[t + 2]]
        if t == 2:   # a cold frame among warm ones: solved on its own
            together[1].reset()
            alone[1].reset()
        got = shapes_from_keypoints(together, frame)
        want = [s.shape_from_keypoints(k) for s, k in zip(alone, frame)]
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
    assert [s.frames for s in together] == [4, 2, 4] == [s.frames for s in alone]
    assert all(s.cpu_s["arap"] > 0 for s in together)
    assert together[0].solver.operators is together[2].solver.operators   # forks of the model's solver
    with pytest.raises(ValueError, match=r"keypoints: expected 3 key-point sets \(one per stream\), got 2"):
        shapes_from_keypoints(together, kps[:2])
    V, F = model.mesher.rest_vertices, model.mesher.faces
    from poe.arap import SmoothedARAP
    other = SmoothedARAP(V, F, model.mesher.handle_ids[:-1], lam=model.mesher.lam)
    with pytest.raises(ValueError, match=r"solver: expected a SmoothedARAP on this model's mesh \(its rest vertices, "
                                         r"handle ids and lam\)"):
        ShapeStream(p, solver=other)


def test_stream_on_a_still_finger_converges_to_the_stateless_result(prop):
    ds, model, p = prop
    clip = ds.audio(int(ds.split["test"][2]))
    stateless = p.mesh(clip)
    stream = p.stream()
    stream.mesh(ds.audio(int(ds.split["test"][5])))  # start from another shape
    for _ in range(60):
        mesh = stream.mesh(clip)
    # both approach the minimiser of the same ARAP energy (the single call: 25 iterations from the
    # nearest anchor, tol 1e-6; the stream: 60 warm-started frames of 3 iterations)
    kp = model.predict_keypoints(p.features(clip)[None])[0]
    converged = model.solver.solve(model.mesher.handle_positions(kp), max_iters=800, tol=1e-13).vertices
    stream_err = np.abs(mesh - converged).max()
    single_err = np.abs(stateless - converged).max()
    # (a stream frame restarts the solver's acceleration every 3 iterations: it converges slowly)
    assert stream_err < 0.1 and single_err < 0.25, (stream_err, single_err)
    assert np.abs(mesh - stateless).max() <= single_err + stream_err + 1e-9
    # and the stream, started far away, did move to this clip's shape
    assert np.abs(mesh - converged).max() < 0.2 * np.abs(stream.previous - model.rest_vertices).max()


def test_mesher_is_the_arap_solve_with_keypoints_and_base_as_handles(fitted_poem):
    ds, model, _ = fitted_poem
    env = ds.finger.envelope
    used = model.keypoints_used
    kp = model.predict_keypoints(model.inputs(ds, [4]))[0]
    mesher = KeypointMesher(ds.finger, used, lam=5e-4, max_iters=40, tol=0.0)
    got = mesher.mesh(kp, start="rest")
    handles = np.concatenate([env.keypoint_ids[used], env.base_ids])  # no key point lies in the base
    ref = SmoothedARAP(env.vertices, env.faces, handles, lam=5e-4).solve(
        np.concatenate([kp[used], env.vertices[env.base_ids]]), max_iters=40, tol=0.0, warm_start=False)
    np.testing.assert_allclose(got, ref.vertices, atol=1e-9)
    np.testing.assert_array_equal(np.sort(mesher.handle_ids), np.sort(handles))
    with pytest.raises(ValueError, match=r"keypoints: expected shape \(7, 3\), got \(6, 3\)"):
        mesher.mesh(kp[:6])
    with pytest.raises(ValueError, match=r"initial: expected shape \(\d+, 3\)"):
        mesher.mesh(kp, initial=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="start: expected one of"):
        mesher.mesh(kp, start="previous")


def test_anchor_meshes_are_the_separate_converged_solves(fitted_poem):
    """The anchors are solved as one batch; each equals its own solve (same start, iterations, tol)."""
    ds, model, _ = fitted_poem
    env = ds.finger.envelope
    used = model.keypoints_used
    anchors = model.anchor_keypoints[:3]
    mesher = KeypointMesher(ds.finger, used, lam=5e-4, anchors=anchors, anchor_iters=30)
    got = mesher.anchor_meshes()
    assert got.shape == (3,) + env.vertices.shape
    handles = np.concatenate([env.keypoint_ids[used], env.base_ids])
    solver = SmoothedARAP(env.vertices, env.faces, handles, lam=5e-4)
    for a, mesh in zip(anchors, got):
        ref = solver.solve(np.concatenate([a.reshape(-1, 3), env.vertices[env.base_ids]]), max_iters=30, tol=1e-9)
        np.testing.assert_allclose(mesh, ref.vertices, atol=1e-8)
    assert mesher.anchor_meshes() is got  # solved once


def test_models_say_what_they_return_through_a_protocol(fitted_poem, learnable):

    ds, model, _ = fitted_poem
    assert isinstance(model, MeshModel)
    knn = POEKNN(fast_config("poe_knn"), ds.finger)
    knn.fit(ds, ds.split["train"])
    assert not isinstance(knn, MeshModel)
    with pytest.raises(ValueError, match="output='mesh' needs a MeshModel"):
        knn.predict_dataset(ds, [0], output="mesh")
    assert Proprioceptor(knn, ds.background, sr=ds.sr).faces is None


def test_fit_does_not_modify_the_callers_config(learnable):
    from poe.data import PoeDataset

    path, _ = learnable
    cfg = fast_config("poem", epochs=2)
    cfg.features.sr = 44100  # the dataset's 16 kHz wins inside the model
    before = copy.deepcopy(config_to_dict(cfg))
    with PoeDataset(path) as ds:
        model = POEM(cfg, ds.finger)
        model.fit(ds, ds.split["train"][:30], ds.split["train"][30:])
    assert config_to_dict(cfg) == before
    assert model.config.features.sr == 16000 and cfg.features.sr == 44100


def test_n_points_renders_every_method_with_the_same_count(fitted_poem):
    ds, model, _ = fitted_poem
    idx = ds.split["test"][:2]
    for n in (500, 1200):
        assert all(c.shape == (n, 3) for c in model.predict_dataset(ds, idx, n_points=n))
    knn = POEKNN(fast_config("poe_knn"), ds.finger)
    knn.fit(ds, ds.split["train"])
    native = knn.predict_dataset(ds, idx)
    for n in (100, 900):  # a subset of the retrieved cloud, or all of it plus repeats
        for c, full in zip(knn.predict_dataset(ds, idx, n_points=n), native):
            assert c.shape == (n, 3)
            assert {tuple(r) for r in c} <= {tuple(r) for r in full}
            if n >= len(full):
                assert {tuple(r) for r in c} == {tuple(r) for r in full}
    with pytest.raises(ValueError, match="n_points: expected an int >= 1, got 0"):
        model.predict_dataset(ds, idx, n_points=0)
    with pytest.raises(TypeError, match="n_points: expected an int or None"):
        model.predict(model.inputs(ds, idx), n_points=2.5)


def test_knn_lookup_table_is_the_whole_training_split(learnable):
    from poe.data import PoeDataset, validation_split

    path, _ = learnable
    with PoeDataset(path) as ds:
        fit, val = validation_split(ds.split["train"], 0.2)
        knn = POEKNN(fast_config("poe_knn"), ds.finger)
        knn.fit(ds, fit, val)
        np.testing.assert_array_equal(np.sort(knn.train_indices), np.sort(np.concatenate([fit, val])))
        # a validation sample retrieves its own cloud
        for i, c in zip(val[:3], knn.predict_dataset(ds, val[:3])):
            np.testing.assert_array_equal(c, ds.cloud(int(i)))


def test_old_names_still_work_with_a_deprecation_warning(fitted_poem):
    ds, model, _ = fitted_poem
    idx = ds.split["test"][:1]
    with pytest.warns(DeprecationWarning, match="predict_clouds"):
        old = model.predict_clouds(ds, idx)
    np.testing.assert_array_equal(old[0], model.predict_dataset(ds, idx)[0])
    with pytest.warns(DeprecationWarning, match="predict_inputs"):
        model.predict_inputs(model.inputs(ds, idx))
    with pytest.warns(DeprecationWarning, match="predict_dataset_meshes"):
        model.predict_dataset_meshes(ds, idx)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.predict_dataset(ds, idx)  # the new names do not warn


def test_proprioceptor_errors(fitted_poem):
    ds, model, _ = fitted_poem
    with pytest.raises(TypeError, match="model: expected a fitted poe ShapeModel, got str"):
        Proprioceptor("runs/poem")
    with pytest.raises(ValueError, match="is not fitted"):
        Proprioceptor(POEM(RunConfig(model="poem"), ds.finger))
    with pytest.raises(ValueError, match="sr: the sample rate"):
        Proprioceptor(model, ds.background)


def test_contact_from_the_same_clip(finger, tmp_path):
    from poe.cli.train import main
    from poe.data import PoeDataset
    from poe.contact import ContactEstimator
    from poe.models import load

    from ..conftest import make_synthetic_dataset

    path = tmp_path / "contact.h5"
    make_synthetic_dataset(path, finger, n=24)  # every third sample touched
    # poe-train trains a contact run from configs/contact.yaml like the shape models
    assert main(["--config", "configs/contact.yaml", "--data", str(path), "--out", str(tmp_path),
                 "--no-progress", "train.epochs=3"]) == 0
    est = load(tmp_path / "contact")
    assert isinstance(est, ContactEstimator)
    with PoeDataset(path) as ds:
        knn = POEKNN(fast_config("poe_knn"), ds.finger)
        knn.fit(ds, ds.split["train"])
        p = Proprioceptor(knn, ds.background, sr=ds.sr, contact=tmp_path / "contact")
        i = int(ds.split["test"][0])
        got = p.contact(ds.audio(i))
        ref = est.predict_dataset(ds, [i])
        np.testing.assert_allclose(got.probability, ref.probability, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(got.location, ref.location, atol=1e-3)
        assert got.force is None  # this dataset has no contact_force
        with pytest.raises(ValueError, match="no contact estimator"):
            Proprioceptor(knn, ds.background, sr=ds.sr).contact(ds.audio(i))
