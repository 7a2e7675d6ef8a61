"""Sensor faults: microphone health through Proprioceptor, warnings in training, mic dropout in POE-M."""

import logging

import numpy as np
import pytest

from poe.data import PoeDataset
from poe.eval import unidirectional_chamfer
from poe.models import POEM, Proprioceptor

from .conftest import fast_config, make_learnable_dataset, train_poem


@pytest.fixture(scope="module")
def dropout_poem(learnable):
    path, _ = learnable
    ds = PoeDataset(path)
    model, _ = train_poem(ds, epochs=150, eval_anchors=4, mic_dropout=0.5)
    yield ds, model
    ds.close()


def _chamfer(model, ds, idx, dead=None):
    from poe.audio import FeatureExtractor

    fx = FeatureExtractor(model.input.config, ds.background, sr=ds.sr)
    clips = np.array(ds.audio_batch(idx))
    if dead is not None:
        clips[:, dead] = 0
    preds = model.predict(fx.transform_batch(clips))
    return float(np.mean([unidirectional_chamfer(ds.cloud(int(i)), p) for i, p in zip(idx, preds)]))


def test_mic_dropout_keeps_the_shape_useful_with_a_dead_mic(dropout_poem, fitted_poem):
    ds, model = dropout_poem
    _, plain, _ = fitted_poem
    test = ds.split["test"]
    assert model.handles_dead_mics and not plain.handles_dead_mics
    for dead in (0, 3):
        # the zeroed microphone is found in the features and left out
        x = model.inputs(ds, test[:3]).copy()
        clips = np.array(ds.audio_batch(test[:3]))
        clips[:, dead] = 0
        from poe.audio import FeatureExtractor

        xd = FeatureExtractor(model.input.config, ds.background, sr=ds.sr).transform_batch(clips)
        found = model.dead_mics(xd)
        assert found[:, dead].all() and found.sum() == 3, found
        assert not model.dead_mics(x).any()
        with_dropout = _chamfer(model, ds, test, dead)
        without = _chamfer(plain, ds, test, dead)
        # the model trained to leave microphones out degrades far less than the one that was not
        assert with_dropout < 0.5 * without, (dead, with_dropout, without)
        assert with_dropout < 2.0 * _chamfer(model, ds, test), dead


def test_dead_argument_and_its_errors(dropout_poem, fitted_poem):
    ds, model = dropout_poem
    _, plain, _ = fitted_poem
    x = model.inputs(ds, ds.split["test"][:2])
    auto = model.predict_keypoints(x)
    none_dead = model.predict_keypoints(x, dead=np.zeros(6, bool))
    np.testing.assert_array_equal(auto, none_dead)  # nothing dead in clean features
    assert np.abs(model.predict_keypoints(x, dead=np.eye(6, dtype=bool)[2]) - auto)[:, model.keypoints_used].max() > 0
    with pytest.raises(ValueError, match=r"dead: expected shape \(2, 6\) or \(6,\), got \(5,\)"):
        model.predict_keypoints(x, dead=np.zeros(5, bool))
    with pytest.raises(ValueError, match="trained without microphone dropout"):
        plain.predict_keypoints(x, dead=np.eye(6, dtype=bool)[0])


def test_proprioceptor_reports_mic_health(fitted_poem):
    ds, model, _ = fitted_poem
    p = Proprioceptor(model, ds.background, sr=ds.sr)
    # (this synthetic data's tones sit 17-20 dB above its background: a quiet clip is the reference)
    assert p.mic_health(np.asarray(ds.background)[:, :4000]).ok
    clip = np.array(ds.audio(int(ds.split["test"][0])))
    clip[4] = 0
    health = p.mic_health(clip)
    assert health.status[4] == "dead" and health.problems.get("mic5") == "dead"
    loud = np.array(ds.audio(int(ds.split["test"][0])))
    loud[1] = np.clip(loud[1].astype(np.int64) * 400, -32768, 32767)
    assert p.mic_health(loud).status[1] == "clipped"
    # without a new background, the stored training background is the reference
    assert Proprioceptor(model).mic_health(clip).status[4] == "dead"


def test_training_on_a_dead_mic_warns_and_names_it(tmp_path, caplog):
    path = tmp_path / "dead.h5"
    make_learnable_dataset(path, n=24, dead_mic=2)
    with PoeDataset(path) as ds, caplog.at_level(logging.WARNING, logger="poe.models.inputs"):
        POEM(fast_config("poem", epochs=1), ds.finger).fit(ds, ds.split["train"][:16], ds.split["train"][16:])
    assert "mic3 dead in" in caplog.text and "mic1" not in caplog.text
