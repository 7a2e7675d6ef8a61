"""Contact episodes in moving-twin streams (opt-in): deformation at the contact, the rest unchanged."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import pytest

from poe.config import config_hash, config_to_dict
from poe.data.stream import StreamContact, StreamData, StreamFile, write_stream
from poe.finger import finger_from_config
from poe.sim.acoustics import AcousticModel
from poe.sim.config import SimConfig
from poe.sim.motion import MotionConfig, simulate_motion
from poe.sim.motion_contact import StreamContactConfig, episode_step
from poe.sim.moving import StreamSimConfig, stream_path
from poe.sim.stream_synthesis import synthesize_stream
from poe.sim.streams import ACOUSTIC_STREAMS, motion_streams, trajectory_streams

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def tracks():
    """The same motion without and with contact episodes (every long hold gets one)."""
    from poe.sim.shard import _models

    cfg = SimConfig()
    _, twin, _, _ = _models(json.dumps(config_to_dict(cfg), sort_keys=True))
    motion = MotionConfig(duration_s=2.5, fem_rate=12.5, hold_s=(0.8, 1.2), camera=False)
    plain = simulate_motion(twin, motion, motion_streams(0, 0))
    off = simulate_motion(twin, motion, motion_streams(0, 0), contact=StreamContactConfig())
    touched = simulate_motion(twin, motion, motion_streams(0, 0), contact=StreamContactConfig(episode_probability=1.0))
    return twin, plain, off, touched


def test_contact_off_is_the_stream_without_an_arm(tracks):
    _, plain, off, _ = tracks
    assert off.contact is None
    np.testing.assert_array_equal(off.vertices, plain.vertices)
    np.testing.assert_array_equal(off.servo_positions, plain.servo_positions)


def test_a_contact_episode_deforms_the_finger_at_the_contact_and_nowhere_else_in_time(tracks):
    twin, plain, _, touched = tracks
    c = touched.contact
    assert len(c.episode_start) >= 1 and c.contact.any()
    start, end = c.episode_start[0], c.episode_end[0]
    assert np.all((touched.time[c.contact] >= start) & (touched.time[c.contact] <= end))
    # before the first episode: the very same frames as the stream without contact
    before = touched.time < start
    np.testing.assert_array_equal(touched.vertices[before], plain.vertices[before])
    np.testing.assert_array_equal(touched.servo_positions[before], plain.servo_positions[before])
    # after it: the same draws and goals; the shape within 0.5 mm (0.14 mm here: the tendons' play and
    # capstan friction keep a trace of the push until the next move), the arm itself is gone
    after = touched.time > c.episode_end[-1] + 0.1
    assert after.any() and not c.contact[after].any()
    assert np.abs(touched.vertices[after] - plain.vertices[after]).max() < 0.5
    # in contact: the surface moves most near the first-touch point, and far more than elsewhere
    k = int(np.argmax(np.where(c.contact, c.contact_depth, 0)))
    assert c.contact_force[k] > 0 and c.contact_depth[k] > 1.0
    disp = np.linalg.norm(touched.vertices[k] - plain.vertices[k], axis=1)       # (n,)
    dist = np.linalg.norm(plain.vertices[k] - c.contact_point[k][None], axis=1)
    assert disp[dist < 10].mean() > 0.5
    assert disp[dist < 10].mean() > 2 * disp[dist > 40].mean()
    assert np.all(np.isnan(c.contact_point[~c.contact])) and np.all(c.contact_depth[~c.contact] == 0)


def test_episode_phases_follow_the_hold():
    ep = type("E", (), {"sweep": np.array([0.0, 1.0, 0.0])})()
    assert episode_step(np.zeros(2), ep, 1.0, 2.0, 1.25).travel_fraction == pytest.approx(0.5)
    s = episode_step(np.zeros(2), ep, 1.0, 2.0, 1.625)
    assert (s.phase, s.travel_fraction, s.sweep_fraction) == ("sweep", 1.0, pytest.approx(0.5))
    r = episode_step(np.zeros(2), ep, 1.0, 2.0, 1.875)
    assert (r.phase, r.travel_fraction, r.sweep_fraction) == ("retract", pytest.approx(0.5), 1.0)
    with pytest.raises(ValueError, match="StreamContactConfig.episode_probability"):
        StreamContactConfig(episode_probability=1.5)


def test_contact_synthesis_equals_the_static_clip_with_contact():
    cfg = SimConfig()
    finger = finger_from_config(cfg.finger)
    ac = AcousticModel(finger, cfg.acoustics, seed=0)
    V = np.asarray(finger.vertices) * [1.0, 1.0, 0.98]
    n, point, depth = cfg.acoustics.n_clip, np.asarray(finger.vertices)[int(finger.outer_ids[100])], 4.0

    def rngs():
        rs = trajectory_streams(0, 3)
        return {k: rs[k] for k in ACOUSTIC_STREAMS}

    shape = lambda t: np.broadcast_to(V, (len(t), *V.shape))  # noqa: E731
    load = lambda t: np.full(len(t), 1.7)  # noqa: E731
    y0, _ = ac.record(V, n, rngs(), temperature=22.3, servo_load=1.7, reference=True, contact_point=point,
                      contact_depth=depth)
    touch = lambda t: (np.broadcast_to(point, (len(t), 3)), np.full(len(t), depth))  # noqa: E731
    y1, _ = synthesize_stream(ac, shape, load, n, rngs(), hop=160, temperature=22.3, contact_at=touch)
    np.testing.assert_allclose(y1, y0, rtol=0, atol=1e-12 * np.abs(y0).max())
    # depth 0 everywhere: bit-identical to the synthesis without an arm
    none = lambda t: (np.full((len(t), 3), np.nan), np.zeros(len(t)))  # noqa: E731
    y2, _ = synthesize_stream(ac, shape, load, n, rngs(), hop=160, temperature=22.3, contact_at=none)
    y3, _ = synthesize_stream(ac, shape, load, n, rngs(), hop=160, temperature=22.3)
    np.testing.assert_array_equal(y2, y3)
    assert np.abs(y1 - y3).max() > 1e-3 * np.abs(y3).max()


def test_stream_names_without_contact_are_unchanged():
    @dataclass
    class Before:       # StreamSimConfig as it was before contact episodes
        sim: SimConfig = field(default_factory=SimConfig)
        motion: MotionConfig = field(default_factory=MotionConfig)

    assert stream_path(StreamSimConfig(), 4).name == f"default-{config_hash(Before())}-s004.h5"
    assert stream_path(StreamSimConfig(contact=StreamContactConfig(episode_probability=0.5)), 4) != \
        stream_path(StreamSimConfig(), 4)


def test_stream_file_contact_labels_round_trip(tmp_path):
    finger = finger_from_config(SimConfig().finger)
    rng = np.random.default_rng(0)
    f, s = 3, 500
    V = np.repeat(np.asarray(finger.vertices, np.float32)[None], f, axis=0)
    contact = StreamContact(contact=np.array([False, True, True]),
                            contact_point=np.array([[np.nan] * 3, [1, 2, 3], [1, 2, 3]], np.float32),
                            contact_depth=np.array([0.0, 2.0, 4.0], np.float32),
                            contact_force=np.array([0.0, 1.0, 3.0], np.float32),
                            penetration=np.array([0.0, 0.5, 0.9], np.float32),
                            episode_start=np.array([0.03]), episode_end=np.array([0.2]))
    data = StreamData(audio=rng.integers(-100, 100, (finger.n_mics, s)).astype(np.int16), reference=None,
                      shape_time=np.arange(f) * 0.04, mesh_vertices=V, tendon_tension=np.ones((f, 4), np.float32),
                      servo_positions=np.full((f, 2), 2048, np.int32), camera_time=np.array([0.0]),
                      keypoints=np.zeros((1, finger.n_keypoints, 3), np.float32),
                      keypoint_visible=np.ones((1, finger.n_keypoints), bool), clouds=[np.zeros((2, 3), np.float32)],
                      contact=contact)
    p = write_stream(tmp_path / "c.h5", data, finger=finger, sr=16000, background=np.zeros((finger.n_mics, 10), np.int16))
    st = StreamFile(p)
    for name in StreamContact.FIELDS:
        np.testing.assert_array_equal(getattr(st.data.contact, name), getattr(contact, name))
    at = st.contact_at([0.02, 0.06])           # half way: depth and force linear, point of the frame in contact
    np.testing.assert_allclose(at["contact_depth"], [1.0, 3.0])
    np.testing.assert_allclose(at["contact_force"], [0.5, 2.0])
    np.testing.assert_allclose(at["contact_point"], [[1, 2, 3], [1, 2, 3]])
    data.contact = StreamContact(**{**contact.__dict__, "contact_depth": np.zeros(2, np.float32)})
    with pytest.raises(ValueError, match=r"contact.contact_depth: expected shape \(3,\), got \(2,\)"):
        data.validate(finger)
