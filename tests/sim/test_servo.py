"""Servo side: tick/mm conversion and the direction-dependent play."""

from __future__ import annotations

import numpy as np
import pytest

from poe.sim.config import ServoConfig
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
