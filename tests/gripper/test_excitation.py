"""Excitation schemes of several speakers and their separation helpers."""

from __future__ import annotations

import numpy as np
import pytest

from poe.audio.excitation import ExcitationConfig, drives, finger_band, gate_slot, slot_gate


def _rngs(n, seed=0):
    return [np.random.default_rng([seed, i]) for i in range(n)]


def test_same_and_independent():
    same = drives(ExcitationConfig(scheme="same"), 3, 5000, 16000, _rngs(3), period=4000)
    assert np.array_equal(same[0], same[2])
    ind = drives(ExcitationConfig(scheme="independent"), 3, 5000, 16000, _rngs(3), period=4000)
    np.testing.assert_array_equal(ind[1], np.random.default_rng([0, 1]).standard_normal(5000))
    assert abs(np.corrcoef(ind)[0, 1]) < 0.05


def test_bands_are_disjoint():
    d = drives(ExcitationConfig(scheme="bands", band=(50.0, 7200.0)), 3, 8000, 16000, _rngs(3), period=4000)
    f = np.fft.rfftfreq(8000, 1 / 16000)
    P = np.abs(np.fft.rfft(d, axis=1)) ** 2
    for i in range(3):
        lo, hi = finger_band((50.0, 7200.0), i, 3)
        assert P[i][(f < lo) | (f >= hi)].max() < 1e-18 * P[i].max()
        assert np.sqrt(np.mean(d[i] ** 2)) == pytest.approx(1.0)
    assert finger_band((0.0, 300.0), 1, 3) == (100.0, 200.0)


def test_slots_partition_the_clip_and_gates_match():
    d = drives(ExcitationConfig(scheme="slots"), 3, 8096, 16000, _rngs(3), period=4000)
    on = d != 0
    assert not np.any(on.sum(axis=0) > 1)              # never two speakers at once
    clip = on[:, -4000:]
    assert [int(np.flatnonzero(c)[0]) for c in clip] == [0, 1333, 2666]
    g = slot_gate(4000, 4000, 1, 3, guard=100)
    assert g.sum() == 2666 - 1333 - 100 and g[1433] and not g[1432]
    a = np.arange(12000, dtype=np.int16).reshape(1, -1)
    gated = gate_slot(a, 4000, 2, 3, guard=0)
    assert gated.dtype == np.int16 and np.array_equal(gated != 0, slot_gate(12000, 4000, 2, 3)[None])


def test_mls_shifts_have_low_cross_correlation():
    d = drives(ExcitationConfig(scheme="mls", mls_bits=12), 3, 4095, 16000, _rngs(3), period=4000)
    assert set(np.unique(d)) == {-1.0, 1.0}
    for lag in range(0, 200, 37):                       # short lags: what an impulse response spans
        assert abs(np.mean(d[0] * np.roll(d[1], lag))) < 2e-3
    np.testing.assert_array_equal(np.roll(d[0], -(4095 // 3)), d[1])


def test_validation_messages():
    with pytest.raises(ValueError, match="scheme"):
        ExcitationConfig(scheme="loud")
    with pytest.raises(ValueError, match=r"rngs: expected 3 generators \(one per finger\), got 2"):
        drives(ExcitationConfig(), 3, 100, 16000, _rngs(2), period=100)
