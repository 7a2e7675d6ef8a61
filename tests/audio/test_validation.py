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
