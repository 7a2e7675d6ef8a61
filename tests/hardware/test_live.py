"""poe-live on a recorded stream: background, streaming features, a POE-M-like predictor, >= 30 Hz."""

from __future__ import annotations

import numpy as np
import pytest

from poe.audio import FeatureConfig, FeatureExtractor
from poe.finger import default_finger
from poe.hardware.config import AudioConfig, LiveConfig
from poe.hardware.live import FrameWriter, KeypointARAPPredictor, run_live
from poe.hardware.microphones import DuplexAudio, ReplayStream

# a hung device must fail the test, not the CI run
pytestmark = pytest.mark.timeout(120)


def recording(seconds=4.0, sr=16000, seed=0):
    """A recorded 8-channel session: noise whose level in mic 0 follows a slow ramp."""
    rng = np.random.default_rng(seed)
    n = int(seconds * sr)
    x = rng.normal(0, 2000, (n, 8))
    x[:, 0] *= 1 + np.linspace(0, 1, n)
    return np.clip(x, -32768, 32767).astype(np.int16)


def make_predictor(finger):
    """A stand-in POE-M: a fixed linear map from features to key-point displacements + smoothed ARAP."""
    fc = FeatureConfig()
    dim = FeatureExtractor(fc, np.zeros((6, 16000), np.int16) + 1, sr=16000).dim
    weights = np.random.default_rng(1).normal(0, 0.01, (dim, 21))
    rest = finger.keypoint_positions

    def keypoints(features):
        return rest + np.clip(np.asarray(features) @ weights, -5, 5).reshape(7, 3)

    return KeypointARAPPredictor(finger, keypoints, fc, max_iters=1), keypoints


def test_live_on_recorded_stream_keeps_up_with_the_windows(tmp_path):
    # The frame rate itself (>= 30 Hz) is measured by `poe-live --replay` (docs/hardware.md), not
    # asserted here: a wall-clock rate in a unit test fails on a loaded machine.
    finger = default_finger()
    predictor, keypoints = make_predictor(finger)
    rec = recording()
    cfg = LiveConfig(audio=AudioConfig(samplerate=16000, settle_s=0.0), hop_s=1 / 30, duration_s=2.0,
                     display="headless", output=tmp_path / "frames", save_every=10, report_every_s=0.5)
    factory = lambda **kw: ReplayStream(rec, kw["samplerate"], 256, kw["callback"], realtime=True)
    audio = DuplexAudio(cfg.audio, stream_factory=factory)
    sink = FrameWriter(cfg.output, predictor.faces, every=cfg.save_every)
    stats = run_live(cfg, predictor, audio=audio, sink=sink)
    # every 31.5 ms window is either shown or counted as dropped (never queued)
    windows = stats.duration_s * 16000 / 504
    assert stats.frames + stats.dropped >= 0.9 * windows, stats.summary()
    assert stats.frames >= 45 and set(stats.latency_ms) == {"audio", "features", "model", "output", "total"}
    assert stats.latency_ms["total"][0] < 1000 / 30
    # frames were written, and each is the ARAP mesh through the predicted key points
    files = sorted((tmp_path / "frames").glob("frame_*.npz"))
    assert len(files) == sink.written >= 5
    frame = np.load(files[-1])
    assert frame["vertices"].shape == finger.envelope.vertices.shape and frame["faces"].shape == finger.envelope.faces.shape


def test_live_shapes_follow_the_features_like_offline_extraction():
    """The live window features equal the offline FeatureExtractor on the same samples."""
    finger = default_finger()
    predictor, keypoints = make_predictor(finger)
    rec = recording(2.0)
    seen = []

    class Recorder:
        faces = predictor.faces

        def extractor(self, background, sr):
            self.fx = predictor.extractor(background, sr)
            self.background = background
            return self.fx

        def predict(self, features):
            seen.append(features)
            return predictor.predict(features)

    rec_pred = Recorder()
    cfg = LiveConfig(audio=AudioConfig(samplerate=16000, settle_s=0.0, channel_map=(0, 1, 2, 3, 4, 5)),
                     duration_s=0.6, display="headless")
    factory = lambda **kw: ReplayStream(rec, kw["samplerate"], 256, kw["callback"], realtime=True)
    audio = DuplexAudio(cfg.audio, stream_factory=factory)
    starts = []
    read_since = audio.read_since
    audio.read_since = lambda frame, **kw: (starts.append(frame), read_since(frame, **kw))[1]
    stats = run_live(cfg, rec_pred, audio=audio, sink=lambda v, t: True)
    assert stats.frames >= 10
    # background = 1 s of the recording (mapped channels), from wherever the stream was when asked
    looped_all = np.concatenate([rec, rec])
    s0 = next(s for s in range(0, len(rec), 256) if np.array_equal(looped_all[s, :6], rec_pred.background[:, 0]))
    np.testing.assert_array_equal(rec_pred.background, looped_all[s0:s0 + 16000, :6].T)
    # every live feature vector is the offline feature of a 0.25 s window on the stream's hop grid
    first = starts[0]
    looped = np.concatenate([rec, rec, rec])[:, :6].T
    fx = rec_pred.fx
    offline = np.array([fx.transform(looped[:, s:s + 3948]) for s in range(first, first + 30 * 504, 504)])
    for f in seen[:8]:
        assert np.min(np.abs(offline - f).max(axis=1)) < 1e-6
