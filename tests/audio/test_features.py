"""FeatureConfig / FeatureExtractor against a direct scipy computation and known identities."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import scipy.signal

from poe.audio import MIC_NAMES, FeatureConfig, FeatureExtractor, mic_index, mic_name
from poe.config import config_from_dict, config_to_dict, load_config, save_config

SR = 16000


@pytest.fixture(scope="module")
def recordings():
    rng = np.random.default_rng(7)
    # per-mic gains so that channels differ
    gains = np.array([0.05, 0.1, 0.2, 0.3, 0.02, 0.15])[:, None]
    background = gains * rng.standard_normal((6, SR))
    clips = gains * rng.standard_normal((5, 6, 4000)) * np.linspace(0.5, 1.5, 5)[:, None, None]
    return np.clip(background, -1, 1), np.clip(clips, -1, 1)


def _oracle(clip, background, *, db=True, mics=range(6), n_fft=168, hop=84, fmin=50.0):
    """Paper's recipe written with scipy.signal.spectrogram directly."""
    kw = dict(fs=SR, window=("tukey", 0.25), nperseg=n_fft, noverlap=n_fft - hop)
    f, _, s_clip = scipy.signal.spectrogram(clip, **kw)
    _, _, s_bg = scipy.signal.spectrogram(background, **kw)
    p_clip, p_bg = s_clip.mean(-1), s_bg.mean(-1)
    keep = f >= fmin
    if db:
        feat = 10 * np.log10(p_clip) - 10 * np.log10(p_bg)
    else:
        feat = p_clip - p_bg
    return np.concatenate([feat[m, keep] for m in mics])


def test_default_dimension_is_documented():
    cfg = FeatureConfig()
    assert cfg.n_freqs == 84 and cfg.dim == 6 * 84 == 504
    freqs = cfg.frequencies
    assert freqs[0] == pytest.approx(SR / 168) and freqs[-1] == pytest.approx(SR / 2)
    assert cfg.window_spec == ("tukey", 0.25)


@pytest.mark.parametrize("db", [True, False])
def test_transform_matches_scipy_recipe(recordings, db):
    background, clips = recordings
    fx = FeatureExtractor(FeatureConfig(db=db), background, sr=SR)
    out = fx.transform(clips[0], sr=SR)
    assert out.shape == (fx.dim,) == (504,)
    np.testing.assert_allclose(out, _oracle(clips[0], background, db=db), rtol=1e-9, atol=1e-12)


def test_batch_equals_single(recordings):
    background, clips = recordings
    fx = FeatureExtractor(FeatureConfig(), background)
    batch = fx.transform_batch(clips)
    assert batch.shape == (5, fx.dim)
    np.testing.assert_allclose(batch, np.stack([fx.transform(c) for c in clips]), rtol=1e-12)


def test_batch_chunking_gives_same_result(recordings, monkeypatch):
    import poe.audio.frontend as frontend

    background, clips = recordings
    fx = FeatureExtractor(FeatureConfig(), background)
    expected = fx.transform_batch(clips)
    monkeypatch.setattr(frontend, "_MAX_FRAME_ELEMENTS", 3 * 46 * 168)  # 3 rows at a time
    np.testing.assert_allclose(fx.transform_batch(clips), expected, rtol=1e-12)


@pytest.mark.parametrize("mics", [(1, 2, 3, 4, 5), (0, 1, 2, 3, 4), (5, 0), (3,)])
def test_microphone_subsets(recordings, mics):
    background, clips = recordings
    fx = FeatureExtractor(FeatureConfig(mics=mics), background)
    assert fx.dim == 84 * len(mics)
    np.testing.assert_allclose(fx.transform(clips[1]), _oracle(clips[1], background, mics=mics), rtol=1e-9, atol=1e-12)
    names = fx.feature_names()
    assert len(names) == fx.dim and names[0].startswith(MIC_NAMES[mics[0]] + "@")


def test_identities(recordings):
    background, clips = recordings
    # a clip equal to the background has zero features (dB and linear)
    same = background[:, :4000]
    for db in (True, False):
        fx = FeatureExtractor(FeatureConfig(db=db), same)
        np.testing.assert_allclose(fx.transform(same), 0.0, atol=1e-12)
    # doubling the amplitude adds 10 log10(4) dB in every bin
    fx = FeatureExtractor(FeatureConfig(), background)
    half = clips[2] / 2
    np.testing.assert_allclose(fx.transform(2 * half) - fx.transform(half), 10 * np.log10(4.0), atol=1e-9)


def test_int16_scaling(recordings):
    background, clips = recordings
    bg16 = np.round(background * 32767).astype(np.int16)
    clip16 = np.round(clips[0] * 32767).astype(np.int16)
    fx16 = FeatureExtractor(FeatureConfig(db=False), bg16)
    fxf = FeatureExtractor(FeatureConfig(db=False), bg16.astype(np.float32) / 32768)
    np.testing.assert_allclose(fx16.transform(clip16), fxf.transform(clip16.astype(np.float64) / 32768), rtol=1e-6)
    np.testing.assert_allclose(fx16.background_power, fxf.background_power, rtol=1e-6)


def test_from_background_power(recordings):
    background, clips = recordings
    cfg = FeatureConfig(mics=(0, 2))
    fx = FeatureExtractor(cfg, background)
    again = FeatureExtractor.from_background_power(cfg, fx.background_power)
    np.testing.assert_array_equal(again.transform(clips[0]), fx.transform(clips[0]))
    with pytest.raises(ValueError, match=r"background power: expected shape \(2, 84\)"):
        FeatureExtractor.from_background_power(cfg, np.ones((6, 84)))


def test_bad_audio(recordings):
    background, clips = recordings
    fx = FeatureExtractor(FeatureConfig(), background)
    with pytest.raises(ValueError, match=r"clip: expected shape \(6, samples\) with 6 channels, got \(5, 4000\)"):
        fx.transform(clips[0][:5])
    with pytest.raises(ValueError, match=r"clip: expected at least 168 samples"):
        fx.transform(clips[0][:, :100])
    bad = clips[0].copy()
    bad[2, 7] = np.nan
    with pytest.raises(ValueError, match="clip: contains NaN or inf"):
        fx.transform(bad)
    bad[2, 7] = np.inf
    with pytest.raises(ValueError, match="clip: contains NaN or inf"):
        fx.transform(bad)
    with pytest.raises(ValueError, match=r"float audio must lie in \[-1, 1\]"):
        fx.transform(clips[0] * 32768)
    with pytest.raises(ValueError, match="expected int16 or float32/float64"):
        fx.transform((clips[0] * 1000).astype(np.int32))
    with pytest.raises(ValueError, match=r"clips: expected shape \(batch, 6, samples\)"):
        fx.transform_batch(clips[0])
    with pytest.raises(ValueError, match=r"clip: expected shape \(6, samples\)"):
        fx.transform(clips)
    with pytest.raises(ValueError, match="clip sr: sample rate 48000 Hz does not match the configured 16000 Hz"):
        fx.transform(clips[0], sr=48000)


def test_bad_background(recordings):
    background, _ = recordings
    with pytest.raises(ValueError, match="background sr: sample rate 44100 Hz does not match"):
        FeatureExtractor(FeatureConfig(), background, sr=44100)
    with pytest.raises(ValueError, match=r"background: expected shape \(6, samples\) with 6 channels"):
        FeatureExtractor(FeatureConfig(), background[:4])
    with pytest.raises(TypeError, match="config: expected a FeatureConfig, got dict"):
        FeatureExtractor({"sr": 16000}, background)
    with pytest.raises(TypeError, match="background sr: expected a sample rate in Hz"):
        FeatureExtractor(FeatureConfig(), background, sr="16 kHz")


def test_silent_background_is_floored(caplog):
    with caplog.at_level(logging.WARNING, logger="poe.audio.features"):
        fx = FeatureExtractor(FeatureConfig(), np.zeros((6, SR)))
    assert "floor" in caplog.text
    out = fx.transform(np.full((6, 4000), 0.0))
    np.testing.assert_array_equal(out, 0.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"window": "kaiser"}, "window: expected one of"),
        ({"tukey_alpha": 1.5}, r"tukey_alpha: expected a number >= 0 and <= 1, got 1.5"),
        ({"mics": (0, 6)}, r"mics: expected distinct channel indices in \[0, 5\]"),
        ({"mics": (1, 1)}, "mics: expected distinct"),
        ({"mics": ()}, "mics: expected distinct"),
        ({"fmin": 3000.0, "fmax": 1000.0}, "fmax: expected None or >= fmin"),
        ({"fmin": 100.0, "fmax": 120.0}, "keeps no FFT bin"),
        ({"fmin": 9000.0}, r"fmin: expected a frequency in \[0, 8000.0\] Hz"),
        ({"n_fft": 1}, "n_fft: expected an int >= 2"),
        ({"hop_length": 0}, "hop_length: expected an int >= 1"),
        ({"scaling": "magnitude"}, "scaling: expected one of 'density', 'spectrum'"),
        ({"clip_s": 0.001}, "clip_s: expected at least n_fft / sr"),
        ({"amin": 0.0}, "amin: expected a number > 0, got 0.0"),
    ],
)
def test_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FeatureConfig(**kwargs)


def test_config_round_trip(tmp_path):
    cfg = FeatureConfig(mics=(1, 2, 3, 4, 5), db=False, fmax=6000.0, window="hann")
    data = config_to_dict(cfg)
    assert data["mics"] == [1, 2, 3, 4, 5]
    back = config_from_dict(FeatureConfig, data)
    assert back == cfg and isinstance(back.mics, tuple)
    path = save_config(cfg, tmp_path / "features.yaml")
    assert load_config(FeatureConfig, path) == cfg
    assert load_config(FeatureConfig, path, ["mics=null"]).dim == 6 * FeatureConfig(fmax=6000.0).n_freqs
    with pytest.raises(ValueError, match="unknown key 'nfft'"):
        config_from_dict(FeatureConfig, {"nfft": 256})


def test_mic_names():
    assert MIC_NAMES[0] == mic_name(0) == "mic1" and mic_name(5) == "mic6"
    assert [mic_index(n) for n in MIC_NAMES] == list(range(6))
    with pytest.raises(ValueError, match="mic name: expected 'mic1'"):
        mic_index("mic0")
    with pytest.raises(ValueError, match="mic index: expected an int >= 0"):
        mic_name(-1)


def test_audio_format_round_trip_and_check(recordings):
    from poe.audio import AudioFormat

    cfg = FeatureConfig(mics=(1, 2))
    assert cfg.audio_format == AudioFormat(sr=16000, n_channels=6, clip_s=0.25, background_s=1.0)
    fmt = AudioFormat(sr=32000, n_channels=8, clip_s=0.5, background_s=2.0)
    back = FeatureConfig.from_audio_format(fmt, mics=(0, 7), db=False)
    assert (back.sr, back.n_channels, back.clip_s, back.background_s) == (32000, 8, 0.5, 2.0)
    assert back.mics == (0, 7) and not back.db and back.audio_format == fmt
    assert back.clip_samples == fmt.clip_samples == 16000
    with pytest.raises(ValueError, match=r"from_audio_format: \['sr'\] come from the AudioFormat"):
        FeatureConfig.from_audio_format(fmt, sr=16000)
    with pytest.raises(TypeError, match="audio_format: expected an AudioFormat, got dict"):
        FeatureConfig.from_audio_format({"sr": 16000})
    cfg.check_audio_format(AudioFormat(clip_s=0.5))  # lengths are not compared by default
    with pytest.raises(ValueError, match=r"config does not match the recording's audio format: "
                                         r"sr=16000 \(audio format: 48000\), n_channels=6 \(audio format: 4\)"):
        cfg.check_audio_format(AudioFormat(sr=48000, n_channels=4))
    with pytest.raises(ValueError, match=r"clip_s=0.25 \(audio format: 0.5\)"):
        cfg.check_audio_format(AudioFormat(clip_s=0.5), lengths=True)
    background, clips = recordings
    fx = FeatureExtractor(FeatureConfig(), background, audio_format=AudioFormat())
    assert fx.transform(clips[0]).shape == (504,)
    with pytest.raises(ValueError, match=r"sr=16000 \(audio format: 44100\)"):
        FeatureExtractor(FeatureConfig(), background, audio_format=AudioFormat(sr=44100))


def test_old_clip_length_keys_of_saved_runs_still_load():
    from poe.config import config_from_dict, config_to_dict

    with pytest.warns(DeprecationWarning, match="config key 'clip_seconds' is deprecated; use 'clip_s'"):
        cfg = config_from_dict(FeatureConfig, {"clip_seconds": 0.5, "background_seconds": 2.0})
    assert (cfg.clip_s, cfg.background_s) == (0.5, 2.0)
    assert "clip_seconds" not in config_to_dict(cfg)
