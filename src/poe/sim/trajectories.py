"""Collection trajectories: servo waypoints over the workspace and probe-contact episodes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import SimConfig
from .servo import mm_to_ticks

__all__ = ["Step", "plan_trajectory"]


@dataclass
class Step:
    """One sample of a trajectory.

    Attributes
    ----------
    goal_ticks : (2,) float
        Commanded servo positions (encoder ticks).
    probe_vertex : int or None
        Outer rest-mesh vertex the probe pushes (None: no contact).
    probe_depth : float
        Probe travel past the first touch (mm).
    new_contact : bool
        First sample of a contact episode (the probe pose is fixed here).
    time : float
        Seconds since the trajectory start.
    """

    goal_ticks: np.ndarray
    probe_vertex: int | None = None
    probe_depth: float = 0.0
    new_contact: bool = False
    time: float = 0.0


def plan_trajectory(cfg: SimConfig, n_samples: int, rng: np.random.Generator, outer_ids: np.ndarray,
                    rest_vertices: np.ndarray) -> list[Step]:
    """Plan ``n_samples`` steps: moves between random waypoints, some holds become contact episodes.

    Waypoints are uniform over the disk of servo rotations ``|theta| <= max_angle`` (both servos
    together reach any bending direction of the hemisphere workspace).
    """
    sc, tc, cc = cfg.servo, cfg.trajectory, cfg.contact
    max_mm = np.radians(sc.max_angle_deg) * sc.pulley_radius
    heights = rest_vertices[outer_ids, 2]
    candidates = outer_ids[(heights >= cc.height[0]) & (heights <= cc.height[1])]
    steps: list[Step] = []
    current = np.zeros(2)
    t = 0.0
    while len(steps) < n_samples:
        r = max_mm * np.sqrt(rng.random())
        phi = rng.uniform(0, 2 * np.pi)
        target = np.array([r * np.cos(phi), r * np.sin(phi)])
        n_move = int(rng.integers(tc.steps_per_move[0], tc.steps_per_move[1] + 1))
        for k in range(1, n_move + 1):
            pos = current + (target - current) * k / n_move
            t += tc.dt
            steps.append(Step(goal_ticks=mm_to_ticks(pos, sc), time=t))
        current = target
        if rng.random() < cc.episode_probability and len(candidates):
            vertex = int(rng.choice(candidates))
            depth = rng.uniform(*cc.depth)
            for k in range(1, cc.steps + 1):
                t += tc.dt
                steps.append(Step(goal_ticks=mm_to_ticks(current, sc), probe_vertex=vertex,
                                  probe_depth=depth * k / cc.steps, new_contact=(k == 1), time=t))
    return steps[:n_samples]
