"""as_float_audio: int16 scaling, float range, dtype and shape checks."""

from __future__ import annotations

import numpy as np
import pytest

from poe.audio import INT16_FULL_SCALE, as_float_audio


def test_int16_full_scale():
    x = np.array([[-32768, -1, 0, 1, 32767]], dtype=np.int16)
    out = as_float_audio(x)
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, x.astype(np.float64) / 32768.0)
    assert out[0, 0] == -1.0 and out[0, -1] == 32767 / 32768 and INT16_FULL_SCALE == 2.0**15


def test_float_passthrough_and_range():
    x = np.linspace(-1, 1, 12, dtype=np.float32).reshape(2, 6)
    np.testing.assert_array_equal(as_float_audio(x), x.astype(np.float64))
    with pytest.raises(ValueError, match=r"audio: float audio must lie in \[-1, 1\], got max \|x\| = 1.5"):
        as_float_audio(x * 1.5)


@pytest.mark.parametrize(
    "x, kwargs, match",
    [
        (np.zeros(10), {}, r"audio: expected shape \(channels, samples\), got \(10,\)"),
        (np.zeros((2, 10)), {"n_channels": 6}, r"expected shape \(6, samples\) with 6 channels, got \(2, 10\)"),
        (np.zeros((6, 10)), {"min_samples": 11}, "expected at least 11 samples"),
        (np.zeros((6, 10), dtype=np.uint8), {}, "expected int16 or float32/float64 audio"),
        (np.zeros((6, 10), dtype=bool), {}, "expected int16 or float32/float64 audio"),
        (np.zeros((6, 10), dtype=np.complex64), {}, "expected int16 or float32/float64 audio"),
        (np.array([[0.0, -np.inf]]), {}, "audio: contains NaN or inf"),
        (np.zeros((3, 6)), {"ndim": 3}, r"expected shape \(batch, channels, samples\)"),
    ],
)
def test_rejects(x, kwargs, match):
    with pytest.raises(ValueError, match=match):
        as_float_audio(x, **kwargs)


def test_nan_names_batch_entries_channels_and_positions():
    clips = np.zeros((20, 6, 400))
    clips[3, 2, 7] = np.nan
    clips[17, 0, 0] = np.inf
    with pytest.raises(ValueError, match=r"^clips: contains NaN or inf in samples \[3, 17\]$"):
        as_float_audio(clips, "clips", ndim=3)
    with pytest.raises(ValueError, match=r"^clip: contains NaN or inf in channels \[2\]$"):
        as_float_audio(clips[3], "clip")
    with pytest.raises(ValueError, match=r"^audio: contains NaN or inf at positions \[7\]$"):
        as_float_audio(clips[3, 2], ndim=None)
    many = np.full((13, 6, 400), -np.inf)
    with pytest.raises(ValueError, match=r"in samples \[0, 1, 2, 3, 4, 5, 6, 7, 8, 9\] and 3 more$"):
        as_float_audio(many, "clips", ndim=3)


def test_any_leading_shape_with_ndim_none():
    x = np.zeros((2, 3, 6, 10), np.float32)
    assert as_float_audio(x, ndim=None).shape == x.shape
    with pytest.raises(ValueError, match=r"audio: expected shape \(\.\.\., samples\), got \(\)"):
        as_float_audio(np.float64(0.0), ndim=None)


BAD = [
    (np.full((6, 4000), 1.5), r"float audio must lie in \[-1, 1\], got max \|x\| = 1.5"),
    (np.where(np.arange(4000) == 9, np.nan, 0.0) * np.ones((6, 1)), r"contains NaN or inf in channels \[0, 1, 2, 3, 4, 5\]"),
    (np.zeros((6, 4000), np.int32), "expected int16 or float32/float64 audio in \\[-1, 1\\], got dtype int32"),
    (np.zeros((6, 100)), r"expected at least 168 samples"),
]


@pytest.mark.parametrize("x, match", BAD)
def test_average_spectrogram_and_features_refuse_the_same(x, match):
    # one rule: average_spectrogram used to accept |x| > 1 that the features refused
    from poe.audio import FeatureConfig, FeatureExtractor, average_spectrogram

    fx = FeatureExtractor(FeatureConfig(), np.zeros((6, 16000)))
    with pytest.raises(ValueError, match="^audio: " + match):
        average_spectrogram(x, 16000)
    with pytest.raises(ValueError, match="^clip: " + match):
        fx.transform(x)
    with pytest.raises(ValueError, match="^clips: " + match
                       .replace(r"channels \[0, 1, 2, 3, 4, 5\]", r"samples \[0\]")):
        fx.transform_batch(x[None])
