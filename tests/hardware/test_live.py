"""poe-live on a recorded stream: background, streaming features, a real (briefly trained) POE-M."""

from __future__ import annotations

import numpy as np
import pytest

from poe.hardware.config import AudioConfig, LiveConfig
from poe.hardware.live import FrameWriter, run_live
from poe.hardware.microphones import DuplexAudio, ReplayStream
from poe.models import Proprioceptor, RunConfig, ShapeStream, TrainConfig

from .conftest import train_tiny_poem

# a hung device must fail the test, not the CI run
pytestmark = pytest.mark.timeout(120)


def recording(seconds=4.0, sr=16000, seed=0):
    """A recorded 8-channel session: noise whose level in mic 0 follows a slow ramp."""
    rng = np.random.default_rng(seed)
    n = int(seconds * sr)
    x = rng.normal(0, 2000, (n, 8))
    x[:, 0] *= 1 + np.linspace(0, 1, n)
    return np.clip(x, -32768, 32767).astype(np.int16)


@pytest.fixture(scope="module")
def poem(tmp_path_factory, finger):
    """A POE-M trained for two epochs on a small synthetic dataset (the live loop only needs a real model)."""
    return train_tiny_poem(tmp_path_factory.mktemp("live"), finger)


def test_live_on_recorded_stream_keeps_up_with_the_windows(tmp_path, poem, finger):
    # The frame rate itself (>= 30 Hz) is measured by `poe-live --replay` (docs/hardware.md), not
    # asserted here: a wall-clock rate in a unit test fails on a loaded machine.
    rec = recording()
    cfg = LiveConfig(audio=AudioConfig(sr=16000, settle_s=0.0), hop_s=1 / 30, duration_s=2.0,
                     display="headless", output=tmp_path / "frames", save_every=10, report_every_s=0.5)
    factory = lambda **kw: ReplayStream(rec, kw["samplerate"], 256, kw["callback"], realtime=True)
    audio = DuplexAudio(cfg.audio, stream_factory=factory)
    sink = FrameWriter(cfg.output, poem.faces, every=cfg.save_every)
    stats = run_live(cfg, poem, audio=audio, sink=sink)
    # every 31.5 ms window is either shown or counted as dropped (never queued)
    windows = stats.duration_s * 16000 / 504
    assert stats.frames + stats.dropped >= 0.9 * windows, stats.summary()
    # (how many are shown depends on the machine's speed: >= 30 Hz is measured by `poe-live --replay`)
    assert stats.frames >= 5 and set(stats.latency_ms) == {"audio", "features", "model", "output", "total"}
    # frames were written, and each is an envelope mesh
    files = sorted((tmp_path / "frames").glob("frame_*.npz"))
    assert len(files) == sink.written >= 1
    frame = np.load(files[-1])
    assert frame["vertices"].shape == finger.envelope.vertices.shape and frame["faces"].shape == finger.envelope.faces.shape


def test_live_shapes_follow_the_features_like_offline_extraction(poem, monkeypatch):
    """The live window features equal the offline FeatureExtractor on the same samples, and every
    frame is the warm-started stream's mesh of that feature vector."""
    rec = recording(2.0)
    seen, made = [], []
    shape = ShapeStream.shape

    def recording_shape(self, features):
        seen.append(np.array(features))
        made.append(self)
        return shape(self, features)

    monkeypatch.setattr(ShapeStream, "shape", recording_shape)
    cfg = LiveConfig(audio=AudioConfig(sr=16000, settle_s=0.0, channel_map=(0, 1, 2, 3, 4, 5)),
                     duration_s=1.0, display="headless")
    factory = lambda **kw: ReplayStream(rec, kw["samplerate"], 256, kw["callback"], realtime=True)
    audio = DuplexAudio(cfg.audio, stream_factory=factory)
    starts, backgrounds = [], []
    read_since, background = audio.read_since, audio.background
    audio.read_since = lambda frame, **kw: (starts.append(frame), read_since(frame, **kw))[1]
    audio.background = lambda: (backgrounds.append(background()), backgrounds[-1])[1]
    shapes = []
    stats = run_live(cfg, poem, audio=audio, sink=lambda v, t: shapes.append(v) or True)
    assert stats.frames >= 3 and len(shapes) == stats.frames
    stream = made[0]
    assert all(m is stream for m in made)  # one stream, its state visible
    assert stream.frames == stats.frames and stream.previous is shapes[-1]
    fx = stream.proprioceptor.extractor
    # background = 1 s of the recording (mapped channels), from wherever the stream was when asked
    looped_all = np.concatenate([rec, rec])
    s0 = next(s for s in range(0, len(rec), 256) if np.array_equal(looped_all[s, :6], backgrounds[0][:, 0]))
    np.testing.assert_array_equal(backgrounds[0], looped_all[s0:s0 + 16000, :6].T)
    # the stream's first frame is the stateless answer to its features
    np.testing.assert_array_equal(shapes[0], Proprioceptor(poem).shape(seen[0]))
    # every live feature vector is the offline feature of a 0.25 s window on the stream's hop grid
    first = starts[0]
    looped = np.concatenate([rec, rec, rec])[:, :6].T
    offline = np.array([fx.transform(looped[:, s:s + 3948]) for s in range(first, first + 30 * 504, 504)])
    for f in seen[:8]:
        assert np.min(np.abs(offline - f).max(axis=1)) < 1e-6


def test_auto_display_without_display_or_output_warns(monkeypatch, caplog):
    from poe.hardware.live import make_sink

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with caplog.at_level("WARNING", logger="poe.hardware.live"):
        assert make_sink(LiveConfig(display="auto"), None) is None
    assert "neither shown nor saved" in caplog.text


def _contact_run(tmp_path, finger, **config) -> None:
    """A contact estimator (``ContactConfig(**config)``, 2 epochs) trained on a small synthetic file,
    saved as ``tmp_path / "contact_run"``."""
    from poe.data import PoeDataset
    from poe.contact import ContactConfig, ContactEstimator

    from ..conftest import make_synthetic_dataset

    path = tmp_path / "contact.h5"
    make_synthetic_dataset(path, finger, n=16)
    cfg_c = ContactConfig(train=TrainConfig(epochs=2, progress=False, device="cpu", val_chamfer=False), **config)
    with PoeDataset(path) as ds:
        est = ContactEstimator(cfg_c, ds.finger)
        est.fit(ds, ds.split["train"][:8], ds.split["train"][8:])
    est.save(tmp_path / "contact_run")


def test_live_reports_contact_with_every_shape(tmp_path, poem, monkeypatch):
    """With a contact run, every frame carries the contact estimate of its own feature vector."""
    _contact_run(tmp_path, poem.finger)
    rec = recording(2.0)
    cfg = LiveConfig(audio=AudioConfig(sr=16000, settle_s=0.0), duration_s=1.0, display="headless",
                     contact_run=tmp_path / "contact_run", output=tmp_path / "frames")
    factory = lambda **kw: ReplayStream(rec, kw["samplerate"], 256, kw["callback"], realtime=True)
    audio = DuplexAudio(cfg.audio, stream_factory=factory)
    got = []
    sink = FrameWriter(cfg.output, poem.faces)
    stats = run_live(cfg, poem, audio=audio, sink=lambda v, t, contact=None: got.append(contact) or sink(v, t, contact))
    assert stats.frames >= 1 and len(got) == stats.frames and all(c is not None and len(c) == 1 for c in got)
    assert stats.contact.startswith(("contact", "no contact"))
    frame = np.load(sorted((tmp_path / "frames").glob("frame_*.npz"))[0])
    np.testing.assert_allclose(frame["contact_location"], got[0].location[0], atol=1e-4)
    assert 0.0 <= float(frame["contact_probability"]) <= 1.0


def test_live_refuses_a_contact_run_that_needs_servo_positions(tmp_path, poem):
    """poe-live reads no servo encoders: a servo-conditioned contact run is refused up front."""
    _contact_run(tmp_path, poem.finger, servo="append")
    rec = recording(2.0)
    cfg = LiveConfig(audio=AudioConfig(sr=16000, settle_s=0.0), duration_s=1.0, display="headless",
                     contact_run=tmp_path / "contact_run")
    factory = lambda **kw: ReplayStream(rec, kw["samplerate"], 256, kw["callback"], realtime=True)
    audio = DuplexAudio(cfg.audio, stream_factory=factory)
    with pytest.raises(ValueError, match="also takes the servo encoder positions .* which poe-live does not read"):
        run_live(cfg, poem, audio=audio, sink=lambda v, t, contact=None: None)


# -- the speaker-drive reference (features.kind = transfer / relative) -------------------------------

def drive_recording(seconds=2.0, sr=16000, seed=1):
    """8 device channels: the drive x on the loopback channels 6 and 7, mic m hears a 3-tap FIR of x."""
    rng = np.random.default_rng(seed)
    n = int(seconds * sr)
    x = rng.normal(0, 2000, n + 2)
    rec = np.zeros((n, 8))
    for m in range(6):
        rec[:, m] = np.convolve(x, [1.0, 0.2 * m - 0.5, 0.1])[2: n + 2] + rng.normal(0, 100, n)
    rec[:, 6] = rec[:, 7] = x[2:]
    return np.clip(rec, -32768, 32767).astype(np.int16)


@pytest.fixture(scope="module")
def transfer_knn(tmp_path_factory):
    from poe.audio import FeatureConfig
    from poe.data import PoeDataset
    from poe.models import POEKNN

    from ..models.test_feature_kinds import make_reference_dataset

    path = tmp_path_factory.mktemp("live") / "reference.h5"
    make_reference_dataset(path, n=20)
    cfg = RunConfig(model="poe_knn", features=FeatureConfig(kind="transfer"))
    with PoeDataset(path) as ds:
        model = POEKNN(cfg, ds.finger)
        model.fit(ds, ds.split["train"])
    return model, path


def test_live_reads_the_reference_channels_for_a_transfer_model(transfer_knn, monkeypatch):
    model, _ = transfer_knn
    rec = drive_recording()
    seen = []
    shape = ShapeStream.shape
    monkeypatch.setattr(ShapeStream, "shape", lambda self, f: (seen.append((self, np.array(f))), shape(self, f))[1])
    cfg = LiveConfig(audio=AudioConfig(sr=16000, settle_s=0.0), duration_s=1.0, display="headless")
    factory = lambda **kw: ReplayStream(rec, kw["samplerate"], 256, kw["callback"], realtime=True)
    audio = DuplexAudio(cfg.audio, stream_factory=factory)
    starts = []
    read_since = audio.read_since
    audio.read_since = lambda frame, **kw: (starts.append((frame, kw.get("with_reference"))), read_since(frame, **kw))[1]
    stats = run_live(cfg, model, audio=audio, sink=lambda v, t: True)
    assert stats.frames >= 3 and all(w for _, w in starts)
    fx = seen[0][0].proprioceptor.extractor
    assert fx.config.kind == "transfer" and fx.background_transfer is not None
    looped = np.concatenate([rec, rec, rec]).T
    first = starts[0][0]
    offline = np.array([fx.transform(looped[:6, s:s + 3948], reference=looped[6:, s:s + 3948])
                        for s in range(first, first + 30 * 504, 504)])
    for _, f in seen[:6]:
        assert np.min(np.abs(offline - f).max(axis=1)) < 1e-6


def test_live_refuses_a_transfer_model_without_reference_channels(transfer_knn):
    model, _ = transfer_knn
    cfg = LiveConfig(audio=AudioConfig(sr=16000, settle_s=0.0, reference_channels=()), duration_s=0.5,
                     display="headless")
    rec = drive_recording(1.5)
    audio = DuplexAudio(cfg.audio, stream_factory=lambda **kw: ReplayStream(rec, kw["samplerate"], 256,
                                                                              kw["callback"], realtime=False))
    with pytest.raises(ValueError, match=r"^audio.reference_channels: the model's features \(kind='transfer'\) need "
                                         r"the speaker drive"):
        run_live(cfg, model, audio=audio, sink=lambda v, t: True)
