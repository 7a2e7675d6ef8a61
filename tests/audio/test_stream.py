"""StreamingFeatureExtractor against FeatureExtractor.transform on the same window."""

from __future__ import annotations

import numpy as np
import pytest

from poe.audio import FeatureConfig, FeatureExtractor, StreamingFeatureExtractor

SR = 16000


@pytest.fixture(scope="module")
def stream_audio():
    rng = np.random.default_rng(3)
    t = np.arange(SR) / SR
    # a slowly changing tone plus noise, so that windows differ
    tone = 0.3 * np.sin(2 * np.pi * (1000 + 2000 * t) * t)
    x = tone[None] * np.linspace(0.5, 1.0, 6)[:, None] + 0.05 * rng.standard_normal((6, SR))
    return np.clip(x, -1, 1), 0.05 * rng.standard_normal((6, SR))


def _feed(sx, audio, sizes):
    out, ends, pos = [], [], 0
    for n in sizes:
        got = sx.push(audio[:, pos : pos + n])
        pos += n
        out += got
        if got:
            ends.append(sx.latest_end)
    return out, ends, pos


def _random_sizes(rng, total):
    sizes = []
    while sum(sizes) < total:
        sizes.append(int(rng.choice([0, 1, 37, 256, 533, 1500, 5000])))
    return sizes


@pytest.mark.parametrize("reuse", [True, False])
@pytest.mark.parametrize("mics", [None, (5, 1)])
def test_stream_matches_offline_windows(stream_audio, reuse, mics):
    audio, background = stream_audio
    fx = FeatureExtractor(FeatureConfig(mics=mics), background)
    sx = StreamingFeatureExtractor(fx, hop_seconds=1 / 30, reuse_frames=reuse)
    rng = np.random.default_rng(0)
    out, ends, pos = _feed(sx, audio, _random_sizes(rng, audio.shape[1]))
    win, hop = sx.window_samples, sx.hop_samples
    # expected windows: the first ends after `win` samples, then one every `hop`
    expected_ends = list(range(win, min(pos, audio.shape[1]) + 1, hop))
    assert len(out) == len(expected_ends) > 20
    for k, e in enumerate(expected_ends):
        np.testing.assert_allclose(out[k], fx.transform(audio[:, e - win : e]), rtol=1e-9, atol=1e-9)
    assert ends[-1] == sx.latest_end == expected_ends[-1]
    np.testing.assert_array_equal(sx.latest, out[-1])


def test_hop_rounding_and_window():
    fx = FeatureExtractor(FeatureConfig(), np.zeros((6, SR)))
    sx = StreamingFeatureExtractor(fx)  # 1/30 s -> 6 FFT hops of 84 samples
    assert sx.hop_samples == 6 * 84 and sx.hop_seconds == pytest.approx(504 / SR)
    assert sx.window_samples == 45 * 84 + 168  # span of the 46 frames of a 0.25 s clip
    exact = StreamingFeatureExtractor(fx, reuse_frames=False)
    assert exact.hop_samples == 533 and exact.window_samples == 4000


def test_block_size_does_not_matter(stream_audio):
    audio, background = stream_audio
    fx = FeatureExtractor(FeatureConfig(), background)
    whole = StreamingFeatureExtractor(fx).push(audio)
    small, _, _ = _feed(StreamingFeatureExtractor(fx), audio, [100] * (SR // 100))
    assert len(whole) == len(small)
    np.testing.assert_allclose(np.stack(whole), np.stack(small), rtol=1e-12, atol=1e-12)


def test_int16_blocks_and_reset(stream_audio):
    audio, background = stream_audio
    fx = FeatureExtractor(FeatureConfig(), background)
    sx = StreamingFeatureExtractor(fx, hop_seconds=0.1)
    a16 = np.round(audio * 32767).astype(np.int16)
    first = sx.push(a16[:, :8000])
    sx.reset()
    assert sx.latest is None and sx.samples_seen == 0
    assert sx.push(a16[:, :1000]) == []
    second = sx.push(a16[:, 1000:8000])
    np.testing.assert_allclose(np.stack(first), np.stack(second), rtol=1e-12)
    np.testing.assert_allclose(first[0], fx.transform(a16[:, : sx.window_samples]), rtol=1e-9, atol=1e-9)


def test_bad_input():
    fx = FeatureExtractor(FeatureConfig(), np.zeros((6, SR)))
    sx = StreamingFeatureExtractor(fx)
    with pytest.raises(ValueError, match=r"block: expected shape \(6, samples\) with 6 channels, got \(4, 10\)"):
        sx.push(np.zeros((4, 10)))
    with pytest.raises(ValueError, match="block: contains NaN or inf"):
        sx.push(np.full((6, 10), np.nan))
    with pytest.raises(ValueError, match="hop_seconds: expected a positive float"):
        StreamingFeatureExtractor(fx, hop_seconds=0)
    with pytest.raises(ValueError, match="window_seconds: expected at least"):
        StreamingFeatureExtractor(fx, window_seconds=0.001)
    with pytest.raises(TypeError, match="extractor: expected a FeatureExtractor"):
        StreamingFeatureExtractor(FeatureConfig())


def test_reused_caller_buffer_is_not_aliased(stream_audio):
    # audio callbacks often refill the same array: the extractor must copy what it keeps
    audio, background = stream_audio
    fx = FeatureExtractor(FeatureConfig(), background)
    sx, ref = StreamingFeatureExtractor(fx), StreamingFeatureExtractor(fx)
    buf = np.empty((6, 100))
    got, expected = [], []
    for start in range(0, 8000, 100):
        buf[:] = audio[:, start : start + 100]
        got += sx.push(buf)
        expected += ref.push(audio[:, start : start + 100].copy())
    assert len(got) == len(expected) > 5
    np.testing.assert_array_equal(np.stack(got), np.stack(expected))
