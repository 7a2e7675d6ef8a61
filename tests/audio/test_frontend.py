"""SpectralFrontEnd against a naive frame-by-frame numpy computation and scipy.signal.spectrogram;
batch and streaming features through the one front end."""

from __future__ import annotations

import inspect
import re
import warnings

import numpy as np
import pytest
import scipy.signal

import poe.audio.stream
from poe.audio import (FeatureConfig, FeatureExtractor, SpectralFrontEnd, StreamingFeatureExtractor,
                       average_spectrogram)

SR = 16000


def _naive_mean_power(x, sr, n_fft, hop, window, detrend, scaling, fmin, fmax):
    """Loop over channels and frames with numpy's FFT: the recipe written out, no shared code."""
    w = scipy.signal.get_window(window, n_fft, fftbins=True)
    norm = sr * np.sum(w**2) if scaling == "density" else np.sum(w) ** 2
    freqs = np.fft.rfftfreq(n_fft, 1 / sr)
    hi = sr / 2 if fmax is None else fmax
    keep = (freqs >= fmin - 1e-6) & (freqs <= hi + 1e-6)
    out = []
    for row in x:
        frames = [row[s : s + n_fft] for s in range(0, len(row) - n_fft + 1, hop)]
        acc = np.zeros(n_fft // 2 + 1)
        for f in frames:
            f = f - f.mean() if detrend else f
            acc += np.abs(np.fft.rfft(w * f)) ** 2
        p = acc / len(frames) / norm
        p[1 : (n_fft + 1) // 2] *= 2  # one-sided: every bin but DC and (even n_fft) Nyquist
        out.append(p[keep])
    return np.array(out)


CASES = [
    dict(n_fft=168, hop=84, window=("tukey", 0.25), detrend=True, scaling="density", fmin=50.0, fmax=None),
    dict(n_fft=168, hop=84, window=("tukey", 0.25), detrend=True, scaling="density", fmin=0.0, fmax=None),
    dict(n_fft=171, hop=50, window="hann", detrend=False, scaling="spectrum", fmin=1000.0, fmax=4000.0),
    dict(n_fft=128, hop=128, window="boxcar", detrend=True, scaling="density", fmin=0.0, fmax=2000.0),
]


@pytest.fixture(scope="module")
def audio():
    rng = np.random.default_rng(11)
    b, a = scipy.signal.butter(2, [500, 5000], btype="band", fs=SR)
    x = scipy.signal.lfilter(b, a, rng.standard_normal((6, 4000)), axis=-1)
    return np.clip(0.1 * x + 0.01, -1, 1)  # a DC offset too, which detrending removes


@pytest.mark.parametrize("case", CASES)
def test_mean_power_matches_naive_loop_and_scipy(audio, case):
    fe = SpectralFrontEnd(SR, n_fft=case["n_fft"], hop_length=case["hop"], window=case["window"],
                          detrend=case["detrend"], scaling=case["scaling"], fmin=case["fmin"], fmax=case["fmax"])
    naive = _naive_mean_power(audio, SR, case["n_fft"], case["hop"], case["window"], case["detrend"],
                              case["scaling"], case["fmin"], case["fmax"])
    ours = fe.mean_power(audio)
    assert ours.shape == naive.shape == (6, fe.n_freqs)
    np.testing.assert_allclose(ours, naive, rtol=1e-10, atol=0)
    f, _, s = scipy.signal.spectrogram(audio, fs=SR, window=case["window"], nperseg=case["n_fft"],
                                       noverlap=case["n_fft"] - case["hop"], scaling=case["scaling"],
                                       detrend="constant" if case["detrend"] else False)
    np.testing.assert_allclose(fe.spectrogram(audio), s[:, fe.band], rtol=1e-10, atol=0)
    np.testing.assert_allclose(fe.frequencies, f[fe.band])
    np.testing.assert_allclose(fe.average(fe.frame_power(audio)), ours, rtol=1e-14)


def test_bins_85_with_dc_84_in_the_feature_band(audio):
    # the documented call keeps DC: n_fft // 2 + 1 = 85 bins; the features start at 50 Hz: 84
    assert average_spectrogram(audio, SR).shape == (6, 85)
    assert average_spectrogram(audio, SR, fmin=50).shape == (6, 84)
    fe = FeatureConfig().front_end()
    assert fe.n_freqs == FeatureConfig().n_freqs == 84 and fe.band == slice(1, 85)
    assert SpectralFrontEnd(SR).n_freqs == 85 and SpectralFrontEnd(SR).frequencies[0] == 0.0
    # the DC bin of the full band is what the feature drops, nothing else changes
    np.testing.assert_array_equal(average_spectrogram(audio, SR)[:, 1:], average_spectrogram(audio, SR, fmin=50))


def test_feature_extractor_uses_the_front_end(audio):
    rng = np.random.default_rng(2)
    background = np.clip(0.05 * rng.standard_normal((6, SR)), -1, 1)
    cfg = FeatureConfig(mics=(4, 0))
    fx = FeatureExtractor(cfg, background)
    fe = fx.front_end
    assert (fe.n_fft, fe.hop_length, fe.band, fe.scaling) == (168, 84, cfg.band, "density")
    np.testing.assert_array_equal(fx.background_power, fe.mean_power(background[[4, 0]]))
    expected = 10 * np.log10(fe.mean_power(audio[[4, 0]])) - 10 * np.log10(fe.mean_power(background[[4, 0]]))
    np.testing.assert_allclose(fx.transform(audio), expected.ravel(), rtol=0, atol=1e-12)
    assert fx.mics == (4, 0)
    np.testing.assert_array_equal(fx.prepare(audio), audio[[4, 0]])


@pytest.mark.parametrize("reuse", [True, False])
def test_batch_and_streaming_features_equal_to_1e12(reuse):
    rng = np.random.default_rng(4)
    b, a = scipy.signal.butter(2, [300, 6000], btype="band", fs=SR)
    stream = np.clip(0.2 * scipy.signal.lfilter(b, a, rng.standard_normal((6, 2 * SR)), axis=-1), -1, 1)
    fx = FeatureExtractor(FeatureConfig(), np.clip(0.1 * rng.standard_normal((6, SR)), -1, 1))
    sx = StreamingFeatureExtractor(fx, hop_seconds=1 / 30, reuse_frames=reuse)
    got = []
    for start in range(0, stream.shape[1], 533):
        got += sx.push(stream[:, start : start + 533])
    win, hop = sx.window_samples, sx.hop_samples
    ends = range(win, stream.shape[1] + 1, hop)
    batch = fx.transform_batch(np.stack([stream[:, e - win : e] for e in ends]))
    assert len(got) == len(batch) > 50
    np.testing.assert_allclose(np.stack(got), batch, rtol=0, atol=1e-12)


def test_stream_reaches_into_no_private_extractor_state():
    src = inspect.getsource(poe.audio.stream)
    assert "extractor._" not in src and "fx._" not in src
    assert not re.search(r"\._(win|band|scale|mean_power|mics|all_mics|bg_power|bg_ref)\b", src)


def test_front_end_errors(audio):
    with pytest.raises(TypeError, match="sr: expected a sample rate in Hz, got str"):
        SpectralFrontEnd("16000")
    with pytest.raises(ValueError, match="sr: expected a sample rate > 0 Hz"):
        SpectralFrontEnd(0)
    with pytest.raises(ValueError, match="n_fft: expected an int >= 2"):
        SpectralFrontEnd(SR, n_fft=1)
    with pytest.raises(ValueError, match="scaling: expected 'density' or 'spectrum'"):
        SpectralFrontEnd(SR, scaling="psd")
    with pytest.raises(ValueError, match=r"audio: expected at least 168 samples"):
        SpectralFrontEnd(SR).mean_power(audio[:, :100])
    fe = SpectralFrontEnd(SR)
    with pytest.raises(ValueError, match="read-only"):
        fe.scale[0] = 1.0
    assert "n_freqs=85" in repr(fe)


def test_deprecated_mean_frame_power(audio):
    from poe.audio.spectrogram import mean_frame_power

    fe = FeatureConfig().front_end()
    with pytest.warns(DeprecationWarning, match="mean_frame_power is deprecated"):
        old = mean_frame_power(audio, 168, 84, fe.window, True, fe.band)
    np.testing.assert_array_equal(old * fe.scale, fe.mean_power(audio))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fe.mean_power(audio)  # the new path warns about nothing


def test_every_old_public_name_still_imports():
    import poe.audio
    import poe.audio.features
    import poe.audio.spectrogram

    old = ["AudioFormat", "MIC_NAMES", "FeatureConfig", "FeatureExtractor", "StreamingFeatureExtractor",
           "average_spectrogram", "power_spectrogram", "power_to_db", "fft_frequencies", "band_bins",
           "frame_count", "get_window", "mic_name", "mic_index", "as_float_audio", "INT16_FULL_SCALE"]
    assert all(hasattr(poe.audio, n) and n in poe.audio.__all__ for n in old)
    assert all(hasattr(poe.audio.spectrogram, n) for n in poe.audio.spectrogram.__all__ + ["WINDOWS", "mean_frame_power"])
    assert all(hasattr(poe.audio.features, n) for n in poe.audio.features.__all__)
