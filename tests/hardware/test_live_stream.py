"""poe-live --replay of a moving-twin stream file at a 10 ms hop: rate, newest-sample latency, Kalman."""

from __future__ import annotations

import time

import numpy as np
import pytest

from poe.cli import live as live_cli
from poe.data.stream import StreamData, write_stream
from poe.hardware.config import AudioConfig, LiveConfig
from poe.hardware.live import run_live
from poe.hardware.microphones import DuplexAudio

from .conftest import train_tiny_poem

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
    return train_tiny_poem(tmp_path_factory.mktemp("live"), finger, clip_s=0.05)   # 50 ms windows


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


def test_replay_delivers_each_block_at_its_due_time_and_latency_counts_from_it():
    """A real-time replay delivers block k when its last sample is due (t0 + (k + 1) blocks), never
    before, and DuplexAudio.arrival_time is that due time (a late replay thread counts as latency)."""
    from poe.hardware.microphones import ReplayStream

    got = []
    rec = np.zeros((1600, 8), np.int16)
    stream = ReplayStream(rec, 16000, 80, lambda i, o, f, t, s: got.append(time.monotonic()), realtime=True)
    assert stream.due_time(0) is None                           # not started
    stream.start()
    time.sleep(0.1)
    stream.stop()
    t0 = stream.t0
    assert stream.due_time(0) == stream.due_time(79) == pytest.approx(t0 + 80 / 16000, abs=1e-12)
    assert stream.due_time(80) == pytest.approx(t0 + 160 / 16000, abs=1e-12)
    for k, t in enumerate(got):                                 # never early
        assert t >= t0 + (k + 1) * 80 / 16000 - 1e-6
    assert ReplayStream(rec, 16000, 80, None, realtime=False).due_time(5) is None

    cfg = AudioConfig(sr=16000, settle_s=0.0, blocksize=80, channel_map=(0, 1, 2, 3, 4, 5))
    made = []
    audio = DuplexAudio(cfg, stream_factory=lambda **kw: made.append(ReplayStream(rec, 16000, 80, kw["callback"])) or made[-1])
    with audio:
        audio.read_since(400, timeout_s=2.0)
        assert audio.arrival_time(399) == made[0].due_time(399) == pytest.approx(made[0].t0 + 400 / 16000, abs=1e-12)


def test_exact_hop_live_windows_are_the_offline_features_every_160_samples(stream_file, poem, monkeypatch):
    """exact_hop=True: a window every 160 samples (100 Hz, not 168), each the offline features of the
    800 samples ending there; the loop runs on one torch thread with a 1 ms GIL switch interval and
    restores both afterwards; CPU per shape is split by stage."""
    import sys

    import torch

    from poe.data.stream import StreamFile
    from poe.models import ShapeStream

    seen, during = [], []
    shape = ShapeStream.shape
    monkeypatch.setattr(ShapeStream, "shape", lambda self, f: (seen.append((np.array(f), self)), shape(self, f))[1])
    threads, interval = torch.get_num_threads(), sys.getswitchinterval()
    cfg = LiveConfig(audio=AudioConfig(sr=16000, settle_s=0.0, blocksize=80, channel_map=(0, 1, 2, 3, 4, 5)),
                     hop_s=0.01, exact_hop=True, duration_s=1.0, display="headless", report_every_s=0.5)
    factory = live_cli.replay_factory(stream_file, cfg.audio.input_channels, cfg.audio.channel_map)
    sink = lambda v, t: during.append((torch.get_num_threads(), sys.getswitchinterval())) or True  # noqa: E731
    audio = DuplexAudio(cfg.audio, stream_factory=factory)
    starts, read_since = [], audio.read_since
    audio.read_since = lambda frame, **kw: (starts.append(frame), read_since(frame, **kw))[1]
    stats = run_live(cfg, poem, audio=audio, sink=sink)
    assert (torch.get_num_threads(), sys.getswitchinterval()) == (threads, interval)
    assert set(during) == {(1, 0.001)}
    fx = seen[0][1].proprioceptor.extractor
    st = StreamFile(stream_file)
    played = np.tile(np.concatenate([st.background, st.data.audio], axis=1), 2)   # what the replay plays (looped)
    first = starts[0]           # the stream position where the loop began (after the background)
    offline = np.array([fx.transform(played[:, e - 800:e]) for e in range(first + 800, first + 800 + 200 * 160, 160)])
    ks = []
    for f, _ in seen[:20]:      # each live window is the offline window ending at first + 800 + 160 k for some k
        err = np.abs(offline - f).max(axis=1)
        assert err.min() < 1e-6
        ks.append(int(np.argmin(err)))
    assert np.all(np.diff(ks) >= 1), ks
    assert stats.frames + stats.dropped >= 0.8 * stats.duration_s * 100, stats.summary()
    assert {"features", "keypoints", "arap"} <= set(stats.cpu_ms) and all(v > 0 for v in stats.cpu_ms.values())
    assert stats.cpu_per_frame_ms == pytest.approx(sum(stats.cpu_ms.values()))
    assert "CPU per shape" in stats.summary()


def test_stream_max_iters_replaces_the_models_warm_iterations(poem):
    from poe.models import Proprioceptor, ShapeStream

    p = Proprioceptor(poem)
    kp = np.asarray(poem.finger.keypoint_positions, np.float64)
    targets = [kp, kp + [0.0, 0.0, -2.0], kp + [0.0, 0.0, -4.0]]
    s = p.stream(stream_max_iters=1)
    got = [s.shape_from_keypoints(k) for k in targets]
    # oracle: the solver called directly, the first frame cold (as the stream does), then 1 warm iteration each
    solver = poem.mesher.solver.fork()
    solver.reset()
    mesher = poem.mesher
    initial = mesher.anchor_meshes()[mesher.nearest_anchor(targets[0])] if mesher.anchors is not None else None
    want = [solver.solve(mesher.handle_positions(targets[0]), max_iters=mesher.max_iters, tol=mesher.tol,
                         initial=initial).vertices]
    want += [solver.solve(mesher.handle_positions(k), max_iters=1, tol=mesher.tol, warm_start=True).vertices
             for k in targets[1:]]
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g, w)
    assert s.cpu_s["arap"] > 0 and s.frames == 3
    # prime: the same solve, not counted; the next frame continues from it
    primed = p.stream(stream_max_iters=1)
    features = np.zeros(poem.input_dim)
    primed.prime(features)
    assert primed.frames == 0 and primed.cpu_s == {"keypoints": 0.0, "arap": 0.0}
    np.testing.assert_array_equal(primed.previous, p.shape(features))
    with pytest.raises(ValueError, match="stream_max_iters: expected >= 1, got 0"):
        ShapeStream(p, stream_max_iters=0)
    with pytest.raises(TypeError, match="stream_max_iters: expected an int or None, got float"):
        ShapeStream(p, stream_max_iters=2.0)
    with pytest.raises(ValueError, match="live.stream_max_iters: expected an int >= 1, got 0"):
        LiveConfig(stream_max_iters=0)
