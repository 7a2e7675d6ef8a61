"""poe-live --replay of a moving-twin stream file at a 10 ms hop: rate, newest-sample latency, Kalman."""

from __future__ import annotations

import numpy as np
import pytest

from poe.cli import live as live_cli
from poe.data.stream import StreamData, write_stream
from poe.hardware.config import AudioConfig, LiveConfig
from poe.hardware.live import run_live
from poe.hardware.microphones import DuplexAudio
from poe.models import POEM, RunConfig, TrainConfig

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def stream_file(tmp_path_factory, finger):
    rng = np.random.default_rng(0)
    n = 16000 * 2
    audio = rng.normal(0, 2000, (finger.n_mics, n)).clip(-32768, 32767).astype(np.int16)
    audio[0] = (audio[0] * np.linspace(0.5, 1.5, n)).astype(np.int16)
    V = np.repeat(np.asarray(finger.vertices, np.float32)[None], 2, axis=0)
    data = StreamData(audio=audio, reference=None, shape_time=np.array([0.0, 2.0]), mesh_vertices=V,
                      tendon_tension=np.zeros((2, 4), np.float32), servo_positions=np.full((2, 2), 2048, np.int32),
                      camera_time=np.array([0.0]), keypoints=np.zeros((1, finger.n_keypoints, 3), np.float32),
                      keypoint_visible=np.ones((1, finger.n_keypoints), bool), clouds=[np.zeros((3, 3), np.float32)])
    bg = rng.normal(0, 2000, (finger.n_mics, 16000)).astype(np.int16)
    return write_stream(tmp_path_factory.mktemp("st") / "s.h5", data, finger=finger, sr=16000, background=bg)


@pytest.fixture(scope="module")
def poem(tmp_path_factory, finger):
    from poe.data import PoeDataset

    from ..conftest import make_synthetic_dataset

    path = tmp_path_factory.mktemp("live") / "synthetic.h5"
    make_synthetic_dataset(path, finger, n=16, n_clip=800)          # 50 ms windows
    cfg = RunConfig(model="poem", train=TrainConfig(epochs=2, progress=False, device="cpu", val_chamfer=False))
    cfg.poem.eval_anchors = 2
    cfg.poem.anchor_iters = 10
    cfg.features.clip_s = 0.05
    with PoeDataset(path) as ds:
        model = POEM(cfg, ds.finger)
        model.fit(ds, ds.split["train"][:8], ds.split["train"][8:])
    return model


def _first_frames(factory, n):
    got = []
    stream = factory(samplerate=16000, blocksize=80, dtype="int16", channels=(8, 1),
                     callback=lambda indata, outdata, frames, t, s: got.append(np.array(indata)))
    stream.realtime = False
    stream.start()
    while sum(len(g) for g in got) < n:
        pass
    stream.stop()
    return np.concatenate(got)[:n]


def test_replay_factory_plays_background_then_the_stream(stream_file):
    from poe.data.stream import StreamFile

    st = StreamFile(stream_file)
    frames = _first_frames(live_cli.replay_factory(stream_file, 8, (2, 3, 4, 5, 6, 7)), 16000 + 400)
    np.testing.assert_array_equal(frames[:16000, 2:].T, st.background)
    np.testing.assert_array_equal(frames[16000:, 2:].T, st.data.audio[:, :400])
    assert not frames[:, :2].any()


@pytest.mark.parametrize("temporal", ["none", "kalman"])
def test_live_replay_of_a_stream_at_a_10ms_hop(stream_file, poem, temporal):
    cfg = LiveConfig(audio=AudioConfig(sr=16000, settle_s=0.0, blocksize=80, channel_map=(0, 1, 2, 3, 4, 5)),
                     hop_s=0.01, duration_s=1.0, display="headless", report_every_s=0.5, temporal=temporal,
                     max_backlog=2)
    factory = live_cli.replay_factory(stream_file, cfg.audio.input_channels, cfg.audio.channel_map)
    stats = run_live(cfg, poem, audio=DuplexAudio(cfg.audio, stream_factory=factory))
    hop = 2 * 84                                   # 10 ms rounded to whole FFT hops: 168 samples (10.5 ms)
    windows = stats.duration_s * 16000 / hop
    assert stats.frames + stats.dropped >= 0.8 * windows, stats.summary()
    # timings are not asserted (a loaded machine); the rate and p95 are measured by poe-live --replay
    assert stats.frames >= 2
    p50, p95 = stats.newest_to_mesh_ms
    assert 0 < p50 <= p95
    assert "newest sample -> mesh" in stats.summary()


def test_live_config_refuses_an_unknown_temporal_model():
    with pytest.raises(ValueError, match="live.temporal: expected 'none' or 'kalman', got 'lstm'"):
        LiveConfig(temporal="lstm")
