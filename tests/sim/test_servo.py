"""Servo side: tick/mm conversion and the direction-dependent play."""

from __future__ import annotations

import numpy as np
import pytest

from poe.sim.config import TwinServoConfig as ServoConfig
from poe.sim.servo import ServoModel, mm_to_ticks, ticks_to_mm


def test_ticks_mm_roundtrip_and_scale():
    cfg = ServoConfig(pulley_radius=8.0)
    # A full revolution is 4096 ticks = 2 pi r of tendon.
    assert ticks_to_mm(cfg.center_tick + 4096, cfg) == pytest.approx(2 * np.pi * 8.0)
    ticks = np.array([0.0, 1000.0, 2048.0, 4095.0])
    np.testing.assert_allclose(mm_to_ticks(ticks_to_mm(ticks, cfg), cfg), ticks)


def test_equal_encoder_readings_from_opposite_directions_differ_by_twice_the_play():
    cfg = ServoConfig(play=0.8)
    servo = ServoModel(cfg, ((0, 2), (1, 3)), 4)
    goal = np.array([2048 + 600, 2048])
    servo.tendon_targets(np.array([2048 + 900, 2048]))     # approach from above
    from_above = servo.tendon_targets(goal)
    servo.reset()
    servo.tendon_targets(np.array([2048 + 300, 2048]))     # approach from below
    from_below = servo.tendon_targets(goal)
    assert from_above[0] - from_below[0] == pytest.approx(2 * 0.8)
    # Antagonists move together: the released tendon is let out by the same amount.
    assert from_above[2] == pytest.approx(-from_above[0])
    assert from_above[1] == 0.0 and from_above[3] == 0.0


def test_encoder_droops_under_load():
    cfg = ServoConfig(servo_compliance=2.0, encoder_noise=0.0)
    servo = ServoModel(cfg, ((0, 2), (1, 3)), 4)
    r = servo.encoder_readings(np.array([3000, 2048]), np.array([5.0, 0.0, 0.0, 0.0]), np.random.default_rng(0))
    np.testing.assert_array_equal(r, [2990, 2048])


def test_goal_shape_is_checked():
    servo = ServoModel(ServoConfig(), ((0, 2), (1, 3)), 4)
    with pytest.raises(ValueError, match=r"goal_ticks: expected shape \(2,\)"):
        servo.tendon_targets(np.zeros(3))


def test_zero_friction_is_the_constant_play_operator():
    """channel_friction = 0 gives the play operator of half width ``play`` whatever the bend and load."""
    cfg = ServoConfig(play=0.8, channel_friction=0.0)
    servo = ServoModel(cfg, ((0, 2), (1, 3)), 4)
    rng = np.random.default_rng(3)
    state = np.zeros(2)
    for _ in range(50):
        goal = 2048 + rng.integers(-900, 900, 2)
        out = servo.tendon_targets(goal, tensions=rng.uniform(0, 10, 4), bends=rng.uniform(0, 2, 4))
        s = ticks_to_mm(goal, cfg)
        state = np.minimum(np.maximum(state, s - 0.8), s + 0.8)     # naive backlash
        np.testing.assert_allclose(out[[0, 1]], state)


def test_capstan_dead_band():
    """Half width = play + T (exp(mu phi) - 1) / k of the pair's worse tendon."""
    cfg = ServoConfig(play=0.8, channel_friction=0.3)
    servo = ServoModel(cfg, ((0, 2), (1, 3)), 4)
    T = np.array([6.0, 0.0, 1.0, 2.0])
    phi = np.array([1.0, 0.0, 0.2, 1.5])
    k = cfg.tendon_stiffness
    expected = [0.8 + max(6.0 * (np.exp(0.3) - 1), 1.0 * (np.exp(0.06) - 1)) / k,
                0.8 + max(0.0, 2.0 * (np.exp(0.45) - 1)) / k]
    np.testing.assert_allclose(servo.dead_band(T, phi), expected)
    np.testing.assert_allclose(servo.dead_band(), [0.8, 0.8])
    # The nylon tendon's series stiffness from its diameter, modulus and length.
    assert k == pytest.approx(3000.0 * np.pi * 0.25 ** 2 / 150.0)
