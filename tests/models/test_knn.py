import numpy as np
import pytest

from poe.data import PoeDataset
from poe.models import POEKNN, KNNConfig, PositionKNN, Proprioceptor, load

from .conftest import fast_config


def _naive_nearest(z_query, z_train, metric):
    out = []
    for q in z_query:
        if metric == "euclidean":
            d = [np.sqrt(((q - t) ** 2).sum()) for t in z_train]
        elif metric == "manhattan":
            d = [np.abs(q - t).sum() for t in z_train]
        else:
            d = [1 - q @ t / np.linalg.norm(q) / np.linalg.norm(t) for t in z_train]
        out.append(int(np.argmin(d)))
    return np.array(out)


@pytest.mark.parametrize("cls", [PositionKNN, POEKNN])
def test_training_input_returns_its_own_cloud(learnable, cls):
    path, _ = learnable
    with PoeDataset(path) as ds:
        model = cls(fast_config(cls.kind), ds.finger)
        train = ds.split["train"]
        model.fit(ds, train)
        x = model.inputs(ds, train)
        unique = np.array([(np.abs(x - row).sum(1) == 0).sum() == 1 for row in x])
        assert unique.sum() >= 0.8 * len(train)  # duplicated inputs have no unique answer
        preds = model.predict_dataset(ds, train[unique])
        for i, p in zip(train[unique], preds):
            np.testing.assert_array_equal(p, ds.cloud(i))


@pytest.mark.parametrize("metric", ["euclidean", "manhattan", "cosine"])
def test_poe_knn_matches_naive_nearest_neighbour(learnable, metric):
    path, _ = learnable
    cfg = fast_config("poe_knn")
    cfg.knn = KNNConfig(k=1, metric=metric)
    with PoeDataset(path) as ds:
        model = POEKNN(cfg, ds.finger)
        train, test = ds.split["train"], ds.split["test"]
        model.fit(ds, train)
        x_train, x_test = model.inputs(ds, train), model.inputs(ds, test)
        mean, std = x_train.mean(0), x_train.std(0)
        std[std < 1e-6] = 1.0
        expected = _naive_nearest((x_test - mean) / std, (x_train - mean) / std, metric)
        np.testing.assert_array_equal(model.retrieve(x_test), expected)
        for k, p in zip(expected, model.predict_dataset(ds, test)):
            np.testing.assert_array_equal(p, ds.cloud(train[k]))


def test_k3_returns_medoid_of_neighbours(learnable):
    path, _ = learnable
    cfg = fast_config("position_knn")
    cfg.knn = KNNConfig(k=3, standardize=False)
    with PoeDataset(path) as ds:
        model = PositionKNN(cfg, ds.finger)
        model.fit(ds, ds.split["train"])
        xs = model.inputs(ds, ds.split["test"])
        xt = model.train_inputs.astype(np.float64)
        for x, got in zip(xs, model.retrieve(xs)):
            nb = np.argsort(np.linalg.norm(xt - x, axis=1), kind="stable")[:3]
            cost = [sum(np.linalg.norm(xt[a] - xt[b]) for b in nb) for a in nb]
            assert got == nb[int(np.argmin(cost))]


@pytest.mark.parametrize("cls", [PositionKNN, POEKNN])
def test_save_load_gives_identical_predictions(learnable, tmp_path, cls):
    path, _ = learnable
    with PoeDataset(path) as ds:
        model = cls(fast_config(cls.kind), ds.finger)
        model.fit(ds, ds.split["train"])
        model.save(tmp_path / "m")
        back = load(tmp_path / "m")
        assert type(back) is cls
        for a, b in zip(model.predict_dataset(ds, ds.split["test"]), back.predict_dataset(ds, ds.split["test"])):
            np.testing.assert_array_equal(a, b)


def test_wrong_feature_dimension_is_a_clear_error(learnable):
    path, _ = learnable
    with PoeDataset(path) as ds:
        model = POEKNN(fast_config("poe_knn"), ds.finger)
        model.fit(ds, ds.split["train"])
        with pytest.raises(ValueError, match=r"inputs: expected shape \(k, 504\), got \(2, 503\)"):
            model.predict(np.zeros((2, 503)))
        unfitted = PositionKNN(fast_config("position_knn"), ds.finger)
        with pytest.raises(ValueError, match="not fitted"):
            unfitted.predict_dataset(ds, [0])


def test_proprioceptor_one_call_matches_dataset_path(learnable):
    path, _ = learnable
    with PoeDataset(path) as ds:
        model = POEKNN(fast_config("poe_knn"), ds.finger)
        model.fit(ds, ds.split["train"])
        prop = Proprioceptor(model, ds.background, sr=ds.sr)
        for i in ds.split["test"][:4]:
            np.testing.assert_array_equal(prop(ds.audio(i)), model.predict_dataset(ds, [i])[0])
        # without a new background the stored training background spectrum is used (same session here)
        np.testing.assert_allclose(Proprioceptor(model).features(ds.audio(3)), prop.features(ds.audio(3)), atol=1e-9)
        servo = PositionKNN(fast_config("position_knn"), ds.finger)
        servo.fit(ds, ds.split["train"])
        with pytest.raises(ValueError, match="does not take audio input"):
            Proprioceptor(servo, ds.background, sr=ds.sr)
        with pytest.raises(ValueError, match="predicts point clouds only"):
            prop.mesh(ds.audio(0))
