"""Servo side of the tendons: XC330 encoder ticks <-> tendon pull-in, with routing hysteresis.

Each servo winds an antagonistic tendon pair on one pulley: rotating by ``theta`` pulls tendon
``a`` in by ``r * theta`` and lets tendon ``b`` out by the same amount.  Friction in the routing
(bushings, channel entry) is modelled as a play (backlash) operator of half width ``play``: the
tendon displacement that reaches the finger lags the pulley by up to ``play`` mm in the direction
of motion, so equal encoder readings reached from different directions give different shapes.
The encoder reports the shaft angle, which droops under the tendon load (the servo's P controller).
"""

from __future__ import annotations

import numpy as np

from .config import ServoConfig

__all__ = ["ServoModel", "ticks_to_mm", "mm_to_ticks"]


def ticks_to_mm(ticks: np.ndarray, cfg: ServoConfig) -> np.ndarray:
    """Pulley arc length (mm) of encoder positions ``ticks`` relative to ``cfg.center_tick``."""
    return cfg.pulley_radius * 2 * np.pi * (np.asarray(ticks, dtype=float) - cfg.center_tick) / cfg.ticks_per_rev


def mm_to_ticks(mm: np.ndarray, cfg: ServoConfig) -> np.ndarray:
    """Inverse of :func:`ticks_to_mm` (float ticks)."""
    return np.asarray(mm, dtype=float) * cfg.ticks_per_rev / (2 * np.pi * cfg.pulley_radius) + cfg.center_tick


class ServoModel:
    """Two servos with play state.

    Parameters
    ----------
    config : ServoConfig
    servo_tendons : tuple of (int, int)
        For each servo, the tendon pulled on positive and on negative rotation.
    n_tendons : int
    """

    def __init__(self, config: ServoConfig, servo_tendons: tuple[tuple[int, int], ...], n_tendons: int):
        self.config = config
        self.servo_tendons = tuple(tuple(p) for p in servo_tendons)
        self.n_tendons = n_tendons
        self.reset()

    def reset(self) -> None:
        """Back to the centre with the play relaxed."""
        self.state = np.zeros(len(self.servo_tendons))

    def tendon_targets(self, goal_ticks: np.ndarray) -> np.ndarray:
        """Advance the play operator to ``goal_ticks`` (s,) and return tendon pull-ins (t,) in mm."""
        goal = np.asarray(goal_ticks, dtype=float)
        if goal.shape != (len(self.servo_tendons),):
            raise ValueError(f"goal_ticks: expected shape ({len(self.servo_tendons)},), got {goal.shape}")
        s = ticks_to_mm(goal, self.config)
        w = self.config.play
        self.state = np.clip(self.state, s - w, s + w)
        targets = np.zeros(self.n_tendons)
        for k, (a, b) in enumerate(self.servo_tendons):
            targets[a] = self.state[k]
            targets[b] = -self.state[k]
        return targets

    def encoder_readings(self, goal_ticks: np.ndarray, tensions: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Present positions (s,) int: the goal minus the load droop, plus encoder noise."""
        cfg = self.config
        goal = np.asarray(goal_ticks, dtype=float)
        load = np.array([tensions[a] - tensions[b] for a, b in self.servo_tendons])
        present = goal - cfg.servo_compliance * load + cfg.encoder_noise * rng.standard_normal(len(goal))
        return np.clip(np.round(present), 0, cfg.ticks_per_rev - 1).astype(np.int64)
