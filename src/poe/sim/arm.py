"""The robot arm's side of a contact episode: first touch on the live shape, then the probe path.

The arm starts ``_START`` mm out along the episode's direction from the point it aims at (the
deformed centre line at the episode's rest height), moves in until the end-effector first touches
the outer surface, then follows the episode's push, sweep and retract with the servo goals held.
The compliant controller backs off along the approach whenever the force would exceed the limit
(:meth:`poe.sim.twin.FingerTwin.step`).
"""

from __future__ import annotations

import numpy as np

from .contact import first_touch, segment_distance
from .trajectories import ArmEpisode, Step
from .twin import FingerTwin, Probe, TwinState

__all__ = ["ArmRunner"]

_START = 200.0  # mm


class ArmRunner:
    """Drives the probe of the episodes of one trajectory on ``twin``.

    Attributes
    ----------
    contact_point : (3,) float or None
        The surface point first touched in the current episode (mm).
    reached : float
        Largest travel past the first touch reached so far in the episode (mm).
    """

    def __init__(self, twin: FingerTwin):
        self.twin = twin
        self.cfg = twin.config.contact
        self._rest_z = np.asarray(twin.finger.vertices)[np.asarray(twin.finger.outer_ids), 2]
        self.reset()

    def reset(self) -> None:
        """Forget the current episode."""
        self.episode: ArmEpisode | None = None
        self.touch: np.ndarray | None = None
        self.contact_point: np.ndarray | None = None
        self.reached = 0.0           # largest travel past the first touch in this episode (mm)
        self.travel = 0.0            # where the arm is now along the approach (mm past first touch)
        self.sweep_fraction = 0.0
        self.stopped = False         # the force limit stopped the push

    def _probe_at(self, centre: np.ndarray) -> Probe:
        ep = self.episode
        if ep.axis is None:
            return Probe.sphere(centre, self.cfg.radius)
        h = 0.5 * self.cfg.capsule_length
        return Probe(centre - h * ep.axis, centre + h * ep.axis, self.cfg.radius)

    def begin(self, episode: ArmEpisode) -> bool:
        """Start ``episode`` on the current shape: find the first touch; False if the arm would miss."""
        self.reset()
        self.episode = episode
        outer = self.twin.W_outer @ self.twin.x
        band = np.abs(self._rest_z - episode.height) <= 2.0
        aim = outer[band].mean(axis=0) if band.any() else outer[np.argmin(np.abs(self._rest_z - episode.height))]
        start = aim + _START * episode.direction
        half = 0.5 * self.cfg.capsule_length if episode.axis is not None else 0.0
        s = first_touch(outer, start, -episode.direction, self.cfg.radius, episode.axis, half)
        if s is None:
            self.episode = None
            return False
        self.touch = start - s * episode.direction
        probe = self._probe_at(self.touch)
        dist, _ = segment_distance(outer, probe.a, probe.b)
        self.contact_point = outer[int(np.argmin(dist))].copy()
        return True

    def step(self, step: Step, rng: np.random.Generator) -> tuple[TwinState, float]:
        """Solve the sample ``step`` of the running episode; returns (state, travel reached past first touch).

        The arm advances from where it stopped in sub-steps of at most ``max_substep`` mm (a larger
        jump of the rigid probe could pass through the surface points); once the force limit stops
        it, it stays there for the rest of the push (the compliant controller holds the force).
        """
        ep = self.episode
        d, sweep = ep.direction, ep.sweep
        if step.phase == "retract":
            path = [(step.travel_fraction * self.reached, step.sweep_fraction)]
        elif self.stopped and step.phase == "push":
            path = [(self.travel, step.sweep_fraction)]
        else:
            travel = step.travel_fraction * ep.travel
            move = np.linalg.norm((travel - self.travel) * d - (step.sweep_fraction - self.sweep_fraction) * sweep)
            n = max(1, int(np.ceil(move / self.cfg.max_substep)))
            t0, s0 = self.travel, self.sweep_fraction
            path = [(t0 + (travel - t0) * k / n, s0 + (step.sweep_fraction - s0) * k / n) for k in range(1, n + 1)]
        for travel, sf in path:
            centre = self.touch - travel * d + sf * sweep
            state = self.twin.step(step.goal_ticks, rng, self._probe_at(centre), force_limit=self.cfg.force_limit,
                                   retreat=d, max_back=max(travel, 0.0))
            self.travel, self.sweep_fraction = travel - state.backoff, sf
            if state.backoff > 0:
                self.stopped = True
                break
        if step.phase != "retract":
            self.reached = max(self.reached, self.travel)
        return state, self.travel
