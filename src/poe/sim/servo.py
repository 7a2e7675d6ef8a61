"""Servo side of the tendons: XC330 encoder ticks <-> tendon pull-in, with routing hysteresis.

Each servo winds an antagonistic tendon pair on one pulley: rotating by ``theta`` pulls tendon
``a`` in by ``r * theta`` and lets tendon ``b`` out by the same amount.  Friction in the routing
is modelled as a play (backlash) operator: the tendon displacement that reaches the finger lags
the pulley by up to ``w`` mm in the direction of motion, so equal encoder readings reached from
different directions give different shapes.  The half width grows with how much the tendon wraps
(capstan: a tendon of tension ``T`` sliding over an accumulated bend ``phi`` needs the extra force
``T (exp(mu phi) - 1)``, which stretches its series stiffness ``k`` by that over ``k`` before the
finger end moves)::

    w = play + max over the pair's tendons of  T_c (exp(mu phi_c) - 1) / k

with ``T_c`` and ``phi_c`` (the bend of the deformed channel beyond its rest bend) of the previous
quasi-static state.  ``mu = 0`` (or a straight, slack finger) gives the constant play ``play``.
The encoder reports the shaft angle, which droops under the tendon load (the servo's P controller).
"""

from __future__ import annotations

import numpy as np

from .config import TwinServoConfig

__all__ = ["ServoModel", "ticks_to_mm", "mm_to_ticks"]


def ticks_to_mm(ticks: np.ndarray, cfg: TwinServoConfig) -> np.ndarray:
    """Pulley arc length (mm) of encoder positions ``ticks`` relative to ``cfg.center_tick``."""
    return cfg.pulley_radius * 2 * np.pi * (np.asarray(ticks, dtype=float) - cfg.center_tick) / cfg.ticks_per_rev


def mm_to_ticks(mm: np.ndarray, cfg: TwinServoConfig) -> np.ndarray:
    """Inverse of :func:`ticks_to_mm` (float ticks)."""
    return np.asarray(mm, dtype=float) * cfg.ticks_per_rev / (2 * np.pi * cfg.pulley_radius) + cfg.center_tick


class ServoModel:
    """Two servos with play state.

    Parameters
    ----------
    config : TwinServoConfig
    servo_tendons : tuple of (int, int)
        For each servo, the tendon pulled on positive and on negative rotation.
    n_tendons : int
    """

    def __init__(self, config: TwinServoConfig, servo_tendons: tuple[tuple[int, int], ...], n_tendons: int):
        self.config = config
        self.servo_tendons = tuple(tuple(p) for p in servo_tendons)
        self.n_tendons = n_tendons
        self.reset()

    def reset(self) -> None:
        """Back to the centre with the play relaxed."""
        self.state = np.zeros(len(self.servo_tendons))

    def dead_band(self, tensions: np.ndarray | None = None, bends: np.ndarray | None = None) -> np.ndarray:
        """Half width (s,) mm of each servo's play for tendon ``tensions`` (t,) N and channel ``bends`` (t,) rad."""
        cfg = self.config
        w = np.full(len(self.servo_tendons), cfg.play)
        if tensions is None or bends is None or cfg.channel_friction == 0:
            return w
        T = np.asarray(tensions, dtype=float)
        phi = np.maximum(np.asarray(bends, dtype=float), 0.0)
        if T.shape != (self.n_tendons,) or phi.shape != (self.n_tendons,):
            raise ValueError(f"tensions, bends: expected shape ({self.n_tendons},), got {T.shape}, {phi.shape}")
        extra = T * np.expm1(cfg.channel_friction * phi) / cfg.tendon_stiffness
        return w + np.array([max(extra[a], extra[b]) for a, b in self.servo_tendons])

    def tendon_targets(self, goal_ticks: np.ndarray, tensions: np.ndarray | None = None,
                       bends: np.ndarray | None = None) -> np.ndarray:
        """Advance the play operator to ``goal_ticks`` (s,) and return tendon pull-ins (t,) in mm.

        ``tensions`` (t,) N and ``bends`` (t,) rad of the previous state set the dead band
        (:meth:`dead_band`); without them it is the constant ``play``.
        """
        goal = np.asarray(goal_ticks, dtype=float)
        if goal.shape != (len(self.servo_tendons),):
            raise ValueError(f"goal_ticks: expected shape ({len(self.servo_tendons)},), got {goal.shape}")
        s = ticks_to_mm(goal, self.config)
        w = self.dead_band(tensions, bends)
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
