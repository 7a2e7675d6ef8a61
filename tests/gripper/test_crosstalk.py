"""Cross-talk physics: off = each finger alone (bit for bit), 1/r spreading, linear superposition."""

from __future__ import annotations

import numpy as np
import pytest

from poe.audio.excitation import ExcitationConfig
from poe.sim.crosstalk import CrossTalkConfig, airborne_path, interface_transmission
from poe.sim.gripper import FingerAudioState, GripperSimConfig, GripperTwin, gripper_record
from poe.sim.streams import ACOUSTIC_STREAMS, trajectory_streams


@pytest.fixture(scope="module")
def twin():
    return GripperTwin(GripperSimConfig())


def _states(twin, bend=True):
    out = []
    for i, t in enumerate(twin.twins):
        V = np.asarray(t.finger.vertices, float).copy()
        if bend:   # a smooth bend towards +x growing with height, different per finger
            V[:, 0] += (0.5 + 0.3 * i) * (V[:, 2] / 110.0) ** 2 * 10
        out.append(FingerAudioState(V.astype(np.float32), False, np.full(3, np.nan), 0.0,
                                    np.array([1.0, 0.5, 0.2, 0.1], np.float32), 22.0 + 0.1 * i))
    return out


def _rngs(twin, tid=3):
    return [{k: trajectory_streams(c.seed, tid)[k] for k in ACOUSTIC_STREAMS} for c in twin.finger_configs]


def test_crosstalk_off_is_each_finger_alone_bit_for_bit(twin):
    states = _states(twin)
    ys, refs = gripper_record(twin, states, 4000, _rngs(twin), crosstalk=CrossTalkConfig(enabled=False),
                              excitation=ExcitationConfig(scheme="independent"))
    alone = _rngs(twin)
    for i, (am, s) in enumerate(zip(twin.acoustics, states)):
        y, ref = am.record(s.vertices, 4000, alone[i], temperature=s.temperature, servo_load=float(s.tension.sum(
            dtype=np.float64)), reference=True)
        assert np.array_equal(ys[i], y) and np.array_equal(refs[i], ref)
    on, _ = gripper_record(twin, states, 4000, _rngs(twin), excitation=ExcitationConfig(scheme="independent"))
    assert not np.array_equal(on[0], ys[0])


def test_spreading_is_one_over_r_with_the_air_delay():
    f = np.array([100.0, 1000.0, 5000.0])
    rcv = np.array([[30.0, 0, 0], [0, 60.0, 0], [0, 0, 120.0], [5.0, 0, 0]])
    H = airborne_path(f, np.zeros(3), 15.0, rcv, 343.0)
    np.testing.assert_allclose(np.abs(H[:, 0]), [0.5, 0.25, 0.125, 1.0], rtol=1e-12)   # r < a: clipped at a
    np.testing.assert_allclose(np.angle(H[1] * np.conj(H[0])) % (2 * np.pi),
                               (-2 * np.pi * f * 0.030 / 343.0) % (2 * np.pi), atol=1e-9)
    assert interface_transmission(1.0, 1.0) == pytest.approx(1.0)
    assert interface_transmission(1.08, 2.73) ** 2 == pytest.approx(4 * 1.08 * 2.73 / 3.81**2)


def test_recording_is_linear_in_the_drives(twin):
    states = _states(twin)
    n, L = 2000, twin.acoustics[0].config.ir_length
    D = np.random.default_rng(5).standard_normal((3, n + L)) * 0.05
    total, _ = gripper_record(twin, states, n, _rngs(twin), nuisances=False, drive=D)
    parts = [gripper_record(twin, states, n, _rngs(twin), nuisances=False, drive=D * (np.arange(3) == k)[:, None])[0]
             for k in range(3)]
    for i in range(3):
        np.testing.assert_allclose(total[i], sum(p[i] for p in parts), atol=1e-12 * np.abs(total[i]).max())
        # the other speakers are quieter than the own one, but not silent
        own, other = np.std(parts[i][i]), np.std(sum(parts[k][i] for k in range(3) if k != i))
        assert 0.01 * own < other < own
    with pytest.raises(ValueError, match=r"drive: expected shape \(3, 6096\), got \(2, 6096\)"):
        gripper_record(twin, states, n, _rngs(twin), drive=D[:2])
