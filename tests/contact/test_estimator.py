"""ContactEstimator: targets, projection, learning, shuffled labels, force absent/present, save/load."""

from __future__ import annotations

import numpy as np
import pytest

from poe.finger import default_finger
from poe.contact import ContactConfig, ContactEstimator, ContactPrediction, best_f1_threshold
from poe.contact.backends import platt_fit, sklearn_available
from poe.contact.surface import SurfaceProjector, contact_targets, height_azimuth, rest_projector

SR, N_CLIP = 16000, 4000
TONES = np.array([700.0, 1900.0, 3300.0, 5100.0])


def make_contact_dataset(path, n=240, *, seed=0, force=False, shuffle=False, reference=False):
    """A format-v1 file whose audio hears contact: the tones at each microphone are damped by
    ``0.7 exp(-(d / 20 mm)^2)`` (d: microphone to contact distance). Contacts (40 %) sit on rest
    outer vertices between 10 and 80 mm high. ``shuffle``: the labels (contact, point, depth,
    force) are permuted across samples after the audio is made, so they are unrelated to it.
    ``reference``: every clip also carries a white-noise drive (``samples/reference``, 2 channels)
    that each microphone hears with the same contact damping (so the drive-referenced kinds apply).
    Returns (contact (n,), point (n, 3), depth (n,))."""
    from poe.data import DatasetWriter, Sample

    finger = default_finger()
    rng = np.random.default_rng(seed)
    t = np.arange(N_CLIP) / SR
    waves = np.sin(2 * np.pi * TONES[:, None] * t)
    outer = finger.outer_ids[(finger.vertices[finger.outer_ids, 2] > 10) & (finger.vertices[finger.outer_ids, 2] < 80)]
    contact = rng.random(n) < 0.4
    point = np.full((n, 3), np.nan)
    point[contact] = finger.vertices[rng.choice(outer, contact.sum())]
    depth = np.where(contact, rng.uniform(1, 6, n), 0.0)
    clips, refs = [], []
    for i in range(n):
        amp = np.full(finger.n_mics, 0.08)
        if contact[i]:
            d = np.linalg.norm(finger.mic_positions - point[i], axis=1)
            amp *= 1 - 0.7 * (1 - np.exp(-depth[i] / 3)) * np.exp(-(d / 20.0) ** 2)
        clip = rng.normal(scale=0.005, size=(finger.n_mics, N_CLIP)) + amp[:, None] * waves.sum(0)[None]
        if reference:
            drive = rng.normal(scale=0.3, size=N_CLIP)
            clip += amp[:, None] * drive[None]
            refs.append((np.repeat(drive[None], 2, axis=0) * 32767).astype(np.int16))
        clips.append((clip * 32767).astype(np.int16))
    if shuffle:
        perm = rng.permutation(n)
        contact, point, depth = contact[perm], point[perm], depth[perm]
    bg = (rng.normal(scale=0.005, size=(finger.n_mics, SR)) * 32767).astype(np.int16)
    bg_ref = None
    if reference:
        drive = rng.normal(scale=0.3, size=SR)
        bg = (bg + 0.08 * drive[None] * 32767).astype(np.int16)
        bg_ref = (np.repeat(drive[None], 2, axis=0) * 32767).astype(np.int16)
    with DatasetWriter(path, finger=finger, sr=SR, background=bg, background_reference=bg_ref,
                       overwrite=True) as w:
        for i in range(n):
            w.append(Sample(audio=clips[i], servo_positions=np.array([2048, 2048]),
                            keypoints=finger.keypoint_positions, keypoint_visible=np.ones(finger.n_keypoints, bool),
                            cloud=finger.vertices[:50], timestamp=0.1 * i, trajectory=i // 20,
                            contact=bool(contact[i]), contact_point=point[i] if contact[i] else None,
                            contact_depth=float(depth[i]), mesh_vertices=finger.vertices,
                            contact_force=float(2.0 * depth[i]) if force else None,
                            reference=refs[i] if reference else None))
    return contact, point, depth


def auroc(score, label):
    """Naive pair-counting AUROC (the oracle of the table's rank formula)."""
    s, y = np.asarray(score), np.asarray(label, bool)
    pos, neg = s[y][:, None], s[~y][None]
    return float(((pos > neg) + 0.5 * (pos == neg)).mean())


def fast(method="mlp", **train):
    from poe.models.config import TrainConfig

    t = dict(epochs=60, batch_size=32, lr=3e-3, patience=60, progress=False, device="cpu", val_chamfer=False)
    t.update(train)
    return ContactConfig(name=f"test_{method}", method=method, train=TrainConfig(**t))


@pytest.fixture(scope="module")
def contact_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("contact")
    files = {}
    for name, kw in {"plain": {}, "force": {"force": True}, "shuffled": {"shuffle": True},
                     "reference": {"reference": True, "n": 120}}.items():
        files[name] = d / f"{name}.h5"
        make_contact_dataset(files[name], **kw)
    return files


def split(n=240):
    idx = np.arange(n)
    return idx[:160], idx[160:190], idx[190:]


# -- geometry ---------------------------------------------------------------------------
def test_projector_matches_trimesh_closest_point(finger):
    trimesh = pytest.importorskip("trimesh")
    proj = rest_projector(finger)
    rng = np.random.default_rng(3)
    pts = finger.vertices[rng.choice(finger.outer_ids, 200)] + rng.normal(scale=4.0, size=(200, 3))
    mesh = trimesh.Trimesh(finger.vertices, proj.faces, process=False)
    ref, ref_d, _ = trimesh.proximity.closest_point(mesh, pts)
    got, face, dist = proj.project(pts)
    np.testing.assert_allclose(dist, ref_d, atol=1e-6)
    np.testing.assert_allclose(got, ref, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(got - pts, axis=1), dist, atol=1e-9)


def test_closest_points_on_triangles_match_trimesh_in_every_region():
    trimesh = pytest.importorskip("trimesh")
    from poe.contact.surface import closest_points_on_triangles

    rng = np.random.default_rng(5)
    tri = rng.normal(size=(4000, 3, 3))
    pts = rng.normal(scale=2.0, size=(4000, 3))  # far and near: all seven Voronoi regions occur
    np.testing.assert_allclose(closest_points_on_triangles(tri, pts), trimesh.triangles.closest_point(tri, pts),
                               atol=1e-9)


def test_projector_of_a_single_triangle_by_hand():
    proj = SurfaceProjector(np.array([[0.0, 0, 0], [10, 0, 0], [0, 10, 0]]), np.array([[0, 1, 2]]))
    got, face, dist = proj.project(np.array([[2.0, 3.0, 4.0], [20.0, -5.0, 0.0]]))
    np.testing.assert_allclose(got, [[2, 3, 0], [10, 0, 0]])  # inside: drop z; outside: the corner
    np.testing.assert_allclose(dist, [4.0, np.hypot(10, 5)])
    with pytest.raises(ValueError, match=r"expected shape \(q, 3\)"):
        proj.project(np.zeros((2, 2)))


def test_height_and_azimuth_by_hand():
    h, az = height_azimuth(np.array([[5.0, 0, 30], [0, 5.0, 40], [-5.0, 0, 50], [0, -5.0, 60]]))
    np.testing.assert_allclose(h, [30, 40, 50, 60])
    np.testing.assert_allclose(az, [0, 90, 180, -90])


def test_targets_material_recovers_the_touched_rest_vertex(contact_files, finger):
    from poe.data import open_dataset

    with open_dataset(contact_files["plain"]) as ds:
        t = contact_targets(ds, location="material")
        # the file's meshes are the rest mesh, so the material point is the contact point itself
        np.testing.assert_allclose(t.location[t.contact], ds.contact_point[ds.contact], atol=1e-4)
        assert np.isnan(t.location[~t.contact]).all() and t.force is None
        near = contact_targets(ds, location="nearest")
        np.testing.assert_allclose(near.location[t.contact], t.location[t.contact], atol=1e-4)
    with pytest.raises(ValueError, match="location: expected"):
        contact_targets(ds, location="geodesic")


# -- small pieces -----------------------------------------------------------------------
def test_best_f1_threshold_by_hand():
    p = np.array([0.1, 0.2, 0.35, 0.4, 0.8, 0.9])
    y = np.array([0, 0, 1, 0, 1, 1], bool)
    # threshold 0.275 (tp 3, fp 1: F1 6/7) beats 0.6 (tp 2, fp 0: F1 0.8) and 0.375 (tp 2, fp 1: 2/3)
    assert best_f1_threshold(p, y) == pytest.approx(0.275)
    assert best_f1_threshold(p, np.zeros(6, bool)) == 0.5


def test_platt_fit_separates_and_orders():
    rng = np.random.default_rng(0)
    s = np.concatenate([rng.normal(-2, 1, 200), rng.normal(2, 1, 200)])
    y = np.arange(400) >= 200
    A, B = platt_fit(s, y)
    assert A > 0.5 and abs(B) < 0.5  # log-odds of two unit Gaussians at +-2 is 4 s, smoothed
    A2, _ = platt_fit(-s, y)
    assert A2 < 0


# -- learning ---------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["mlp", "svm"])
def test_estimator_learns_contact_and_location(contact_files, method):
    from poe.data import open_dataset

    if method == "svm" and not sklearn_available():
        pytest.skip("scikit-learn is not installed (the SVM baseline needs it to fit)")
    fit, val, test = split()
    with open_dataset(contact_files["plain"]) as ds:
        est = ContactEstimator(fast(method), ds.finger)
        info = est.fit(ds, fit, val)
        pred = est.predict_dataset(ds, test)
        t = contact_targets(ds, test)
    assert isinstance(pred, ContactPrediction) and len(pred) == len(test)
    assert info["has_force"] is False and pred.force is None and not pred.has_force
    assert auroc(pred.probability, t.contact) > 0.9
    err = np.linalg.norm(pred.location[t.contact] - t.location[t.contact], axis=1)
    chance = np.linalg.norm(t.location[t.contact][:, None] - t.location[t.contact][None], axis=2)
    assert np.median(err) < 0.6 * np.median(chance)
    # predicted locations lie on the rest outer surface
    _, _, dist = rest_projector(est.finger).project(pred.location)
    assert dist.max() < 1e-6
    assert np.all(pred.depth >= 0) and np.all((pred.probability >= 0) & (pred.probability <= 1))


def test_shuffled_labels_give_chance_auroc(contact_files):
    from poe.data import open_dataset

    fit, val, test = split()
    with open_dataset(contact_files["shuffled"]) as ds:
        est = ContactEstimator(fast("mlp"), ds.finger)
        est.fit(ds, fit, val)
        pred = est.predict_dataset(ds, test)
        auc = auroc(pred.probability, ds.contact[test])
    assert abs(auc - 0.5) < 0.2, auc  # 50 test samples: the null's sd is about 0.08


def test_force_is_learned_when_present_and_absent_otherwise(contact_files, tmp_path):
    from poe.data import open_dataset

    fit, val, test = split()
    with open_dataset(contact_files["force"]) as ds:
        est = ContactEstimator(fast("mlp"), ds.finger)
        assert est.fit(ds, fit, val)["has_force"] is True
        pred = est.predict_dataset(ds, test)
        force, c = ds.contact_force[test], ds.contact[test]
        train_mean = ds.contact_force[fit][ds.contact[fit]].mean()
    assert pred.has_force and pred.force.shape == (len(test),)
    base = np.abs(force[c] - train_mean).mean()
    assert np.abs(pred.force[c] - force[c]).mean() < base  # better than predicting the mean force
    est.save(tmp_path / "f")
    assert ContactEstimator.load(tmp_path / "f").has_force


@pytest.mark.parametrize("method", ["mlp", "svm"])
def test_save_load_round_trip_without_pickles(contact_files, tmp_path, method):
    import json

    from poe.data import open_dataset

    if method == "svm" and not sklearn_available():
        pytest.skip("scikit-learn is not installed")
    fit, val, test = split()
    with open_dataset(contact_files["plain"]) as ds:
        est = ContactEstimator(fast(method, epochs=5), ds.finger)
        est.fit(ds, fit, val)
        x = est.features(ds, test)
    a = est.predict(x)
    out = est.save(tmp_path / method)
    meta = json.loads((out / "model.json").read_text())
    assert meta["kind"] == "contact" and meta["method"] == method
    assert (out / "config.yaml").is_file() and (out / ("checkpoint.pt" if method == "mlp" else "svm.npz")).is_file()
    b = ContactEstimator.load(out).predict(x)
    for name in ("probability", "location", "depth"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=1e-6)
    assert ContactEstimator.load(out).threshold == est.threshold


@pytest.mark.parametrize("kind, method, servo", [
    ("power", "mlp", "none"), ("transfer", "mlp", "none"), ("transfer+coherence", "mlp", "none"),
    ("relative", "mlp", "none"), ("power_relative", "mlp", "none"), ("transfer", "svm", "residual"),
])
def test_save_load_round_trip_of_every_feature_kind(contact_files, tmp_path, kind, method, servo):
    """A saved estimator of any features.kind reloads with its input's whole state (the drive kinds
    also store the background's |H1|^2) and predicts as before."""
    from poe.data import open_dataset

    if method == "svm" and not sklearn_available():
        pytest.skip("scikit-learn is not installed")
    cfg = fast(method, epochs=3)
    cfg.features.kind, cfg.servo, cfg.servo_inputs = kind, servo, servo != "none"
    with open_dataset(contact_files["reference"]) as ds:
        est = ContactEstimator(cfg, ds.finger)
        est.fit(ds, np.arange(80), np.arange(80, 100))
        x = est.features(ds, np.arange(100, 120))
    assert x.shape[1] == est.input_dim == cfg.features.dim + (2 if servo != "none" else 0)
    back = ContactEstimator.load(est.save(tmp_path / "est"))
    assert back.input.config.kind == kind and back.input_dim == est.input_dim
    state, again = est.input.state(), back.input.state()
    assert sorted(again) == sorted(state) == sorted(est.input.state_keys)
    for k in state:
        np.testing.assert_array_equal(again[k], state[k])
    a, b = est.predict(x), back.predict(x)
    for name in ("probability", "location", "depth"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=1e-6)


def test_svm_matches_scikit_learn_decision_function(contact_files):
    pytest.importorskip("sklearn")
    from sklearn.svm import SVC

    from poe.data import open_dataset

    fit, val, test = split()
    with open_dataset(contact_files["plain"]) as ds:
        est = ContactEstimator(fast("svm"), ds.finger)
        est.fit(ds, fit, val)
        z = est.x_norm.transform(est.features(ds, fit))
        zt = est.x_norm.transform(est.features(ds, test))
        ref = SVC(C=est.config.svm.C, gamma=float(est.backend.arrays["gamma"])).fit(z, ds.contact[fit])
    np.testing.assert_allclose(est.backend.decision(zt), ref.decision_function(zt), atol=1e-6)


def test_errors_are_clear(contact_files, finger):
    from poe.data import open_dataset

    est = ContactEstimator(fast(), finger)
    with pytest.raises(ValueError, match="not fitted"):
        est.predict(np.zeros((1, est.input_dim)))
    with pytest.raises(TypeError, match="ContactConfig"):
        ContactEstimator(object(), finger)
    with pytest.raises(ValueError, match="method: expected"):
        ContactConfig(method="knn")
    with open_dataset(contact_files["plain"]) as ds:
        no_contact = np.flatnonzero(~ds.contact)[:40]
        with pytest.raises(ValueError, match="at least 2"):
            est.fit(ds, no_contact[:30], no_contact[30:])
        est.fit(ds, *split()[:2])
    with pytest.raises(ValueError, match=rf"expected shape \(k, {est.input_dim}\)"):
        est.predict(np.zeros((2, 7)))


def test_config_loads_from_yaml_with_overrides():
    from poe.config import load_config

    cfg = load_config(ContactConfig, "configs/contact.yaml", ["method=svm", "svm.C=3", "features.mics=[0, 1, 2]"])
    assert cfg.method == "svm" and cfg.svm.C == 3.0 and cfg.features.mics == (0, 1, 2)
    with pytest.raises(ValueError, match="unknown key 'mlp.width'"):
        load_config(ContactConfig, "configs/contact.yaml", ["mlp.width=3"])
