"""The moving twin: overlap-add synthesis (oracles), the servo profile and stream files."""

import numpy as np
import pytest

from poe.data.stream import StreamData, StreamFile, write_stream
from poe.sim.acoustics import AcousticModel
from poe.sim.config import SimConfig
from poe.sim.motion import MotionConfig, trapezoid_profile
from poe.sim.stream_synthesis import frame_times, ola_render, synthesize_stream
from poe.sim.streams import ACOUSTIC_STREAMS, trajectory_streams
from poe.finger import finger_from_config


def test_ola_constant_response_is_plain_convolution():
    rng = np.random.default_rng(1)
    L, n, hop = 37, 301, 8
    h = rng.standard_normal((2, L))
    d = rng.standard_normal(n + L)
    y = ola_render(d, h, n, hop)
    full = np.stack([np.convolve(d, h[c]) for c in range(2)])    # oracle: numpy's direct convolution
    np.testing.assert_allclose(y, full[:, L:L + n], atol=1e-12)


def test_ola_time_varying_matches_naive_sum():
    rng = np.random.default_rng(2)
    L, n, hop = 11, 97, 5
    d = rng.standard_normal(n + L)
    K = len(frame_times(n, L, hop, 1.0))
    hs = rng.standard_normal((K, 1, L))
    y = ola_render(d, lambda ks: hs[ks], n, hop, chunk=3)
    # naive: y[i] = sum_k sum_l h_k[l] w_k[j] d[j], j = i + L - l, frame k's window on drive index k hop - hop ..
    w = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(2 * hop) / (2 * hop))
    ref = np.zeros(n)
    for i in range(n):
        for k in range(K):
            for ell in range(L):
                j = i + L - ell
                q = j - (k * hop - hop)
                if 0 <= q < 2 * hop and 0 <= j < len(d):
                    ref[i] += hs[k, 0, ell] * w[q] * d[j]
    np.testing.assert_allclose(y[0], ref, atol=1e-12)


def test_static_stream_equals_static_clip():
    cfg = SimConfig()
    finger = finger_from_config(cfg.finger)
    ac = AcousticModel(finger, cfg.acoustics, seed=0)
    V = np.asarray(finger.vertices) * [1.0, 1.0, 0.98]   # some deformed, constant shape
    n = cfg.acoustics.n_clip

    def rngs():
        rs = trajectory_streams(0, 3)
        return {k: rs[k] for k in ACOUSTIC_STREAMS}

    y0, r0 = ac.record(V, n, rngs(), temperature=22.3, servo_load=1.7, reference=True)
    y1, r1 = synthesize_stream(ac, lambda t: np.broadcast_to(V, (len(t), *V.shape)), lambda t: np.full(len(t), 1.7),
                               n, rngs(), hop=160, temperature=22.3)
    # same draws, same response: only the overlap-add's float rounding differs
    np.testing.assert_allclose(y1, y0, rtol=0, atol=1e-12 * np.abs(y0).max())
    np.testing.assert_array_equal(r1, r0)


def test_trapezoid_profile_analytic():
    v, a = 10.0, 20.0                       # reaches v after 0.5 s and 2.5 mm
    t = np.linspace(-1, 5, 6001)
    x = trapezoid_profile(12.0, v, a, t)
    T = 2 * 0.5 + (12.0 - 5.0) / v          # 1.7 s
    assert x[0] == 0 and x[-1] == pytest.approx(12.0)
    assert trapezoid_profile(12.0, v, a, [0.25])[0] == pytest.approx(0.5 * a * 0.25**2)
    assert trapezoid_profile(12.0, v, a, [T / 2])[0] == pytest.approx(6.0)
    assert np.max(np.diff(x) / np.diff(t)) <= v + 1e-9
    short = trapezoid_profile(1.0, v, a, np.array([np.sqrt(1.0 / a)]))  # triangle: half way at its peak
    assert short[0] == pytest.approx(0.5)


def test_motion_config_validation():
    with pytest.raises(ValueError, match="fem_rate must be <= frame_rate"):
        MotionConfig(fem_rate=400.0)


def _stream_data(finger, f=3, c=2, s=500):
    rng = np.random.default_rng(0)
    V = np.repeat(np.asarray(finger.vertices, np.float32)[None], f, axis=0)
    V[1] += 1.0
    return StreamData(audio=rng.integers(-100, 100, (finger.n_mics, s)).astype(np.int16),
                      reference=rng.integers(-100, 100, (1, s)).astype(np.int16),
                      shape_time=np.arange(f) * 0.04, mesh_vertices=V, tendon_tension=np.ones((f, 4), np.float32),
                      servo_positions=np.full((f, 2), 2048, np.int32), camera_time=np.arange(c) / 30.0,
                      keypoints=np.zeros((c, finger.n_keypoints, 3), np.float32),
                      keypoint_visible=np.ones((c, finger.n_keypoints), bool),
                      clouds=[np.zeros((5, 3), np.float32), np.ones((2, 3), np.float32)])


def test_stream_file_round_trip_and_timestamps(tmp_path):
    finger = finger_from_config(SimConfig().finger)
    data = _stream_data(finger)
    bg = np.zeros((finger.n_mics, 100), np.int16)
    p = write_stream(tmp_path / "s.h5", data, finger=finger, sr=16000, background=bg,
                     background_reference=np.zeros((1, 100), np.int16), attrs={"x": 1})
    s = StreamFile(p)
    np.testing.assert_array_equal(s.data.audio, data.audio)
    np.testing.assert_array_equal(s.data.shape_time, data.shape_time)
    np.testing.assert_array_equal(s.data.clouds[1], data.clouds[1])
    assert s.attrs == {"x": 1} and s.duration_s == 500 / 16000
    # linear in time between shape frames: half way between frames 0 and 1 is +0.5 mm
    mid = s.mesh_at([0.02])[0]
    np.testing.assert_allclose(mid, np.asarray(finger.vertices, np.float32).astype(np.float64) + 0.5, atol=1e-5)
    a, r = s.window(500, 100)
    np.testing.assert_array_equal(a, data.audio[:, 400:])
    with pytest.raises(ValueError, match=r"outside the stream's \[0, 500\)"):
        s.window(501, 100)


def test_stream_validation_messages(tmp_path):
    finger = finger_from_config(SimConfig().finger)
    bg = np.zeros((finger.n_mics, 100), np.int16)
    data = _stream_data(finger)
    data.mesh_vertices = data.mesh_vertices[:, :10]
    with pytest.raises(ValueError, match=rf"mesh_vertices: expected shape \(3, {finger.n_vertices}, 3\), got \(3, 10, 3\)"):
        write_stream(tmp_path / "a.h5", data, finger=finger, sr=16000, background=bg,
                     background_reference=np.zeros((1, 100), np.int16))
    data = _stream_data(finger)
    data.shape_time = np.array([0.0, 0.04, 0.04])
    with pytest.raises(ValueError, match="shape_time: expected strictly increasing times"):
        write_stream(tmp_path / "b.h5", data, finger=finger, sr=16000, background=bg,
                     background_reference=np.zeros((1, 100), np.int16))
    assert not (tmp_path / "b.h5").exists()


def test_simulate_stream_end_to_end(tmp_path):
    from poe.sim.moving import StreamSimConfig, simulate_stream

    cfg = StreamSimConfig(motion=MotionConfig(duration_s=0.3, camera=False, hold_s=(0.0, 0.0)))
    s = StreamFile(simulate_stream(cfg, 0, tmp_path / "s.h5"))
    assert s.data.audio.shape == (6, 4800) and s.data.audio.dtype == np.int16
    assert s.data.shape_time[0] == 0 and s.data.shape_time[-1] == pytest.approx(0.3)
    assert len(s.data.camera_time) == 10
    # the finger moves: the shape at the end differs from the rest shape
    assert np.abs(s.data.mesh_vertices[-1] - s.data.mesh_vertices[0]).max() > 0.1
