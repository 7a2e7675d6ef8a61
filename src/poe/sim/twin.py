"""The finger twin: FEM body, tendons, servo play and probe, stepped along a trajectory."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..finger import Finger, finger_from_config
from .config import SimConfig
from .contact import SphereContact, probe_centre
from .camera import vertex_normals
from .embedding import embed_points
from .equilibrium import EquilibriumResult, solve_equilibrium
from .fem import ElasticBody
from .servo import ServoModel
from .tendons import Cable

logger = logging.getLogger(__name__)

__all__ = ["FingerTwin", "TwinState"]


@dataclass
class TwinState:
    """The finger after one quasi-static step.

    Attributes
    ----------
    surface : (n, 3) float64
        Deformed rest-mesh vertices (mm).
    tensions : (t,) float64
        Tendon tensions (N).
    servo_positions : (2,) int64
        Encoder readings (ticks).
    probe : (centre (3,), radius) or None
    contact_point : (3,) float or None
        First-touch point of the probe (mm).
    contact_depth : float
        Probe travel past the first touch (mm).
    result : EquilibriumResult
    """

    surface: np.ndarray
    tensions: np.ndarray
    servo_positions: np.ndarray
    probe: tuple | None
    contact_point: np.ndarray | None
    contact_depth: float
    result: EquilibriumResult


class FingerTwin:
    """Mechanics of the POE finger on a coarse tet mesh with the rest surface embedded.

    Parameters
    ----------
    config : SimConfig
    """

    def __init__(self, config: SimConfig):
        self.config = config
        self.finger: Finger = finger_from_config(config.finger)
        fe = config.fem
        nodes, tets = self.finger.volume_mesh(fe.edge_length)
        self.nodes, self.tets = nodes, tets
        self.body = ElasticBody(nodes, tets, fe.youngs_modulus * fe.stiffness_correction, fe.poisson_ratio)
        clamp = self.finger.config.base_clamp_height + 1e-6
        self.free = np.repeat(nodes[:, 2] > clamp, 3)
        self.cables = [Cable(nodes, tets, p, anchor_radius=fe.anchor_radius) for p in self.finger.tendon_paths]
        self.W_surface = embed_points(nodes, tets, np.asarray(self.finger.vertices))
        self.W_outer = self.W_surface[np.asarray(self.finger.outer_ids)]
        self.servo = ServoModel(config.servo, self.finger.servo_tendons, len(self.cables))
        self.reset()

    def reset(self) -> None:
        """Rest shape, slack tendons, play relaxed."""
        self.x = self.nodes.copy()
        self.tensions = np.zeros(len(self.cables))
        self.servo.reset()

    def surface(self, x: np.ndarray | None = None) -> np.ndarray:
        """Deformed rest-mesh vertices (n, 3) for node positions ``x`` (default: current)."""
        return self.W_surface @ (self.x if x is None else x)

    def probe_pose(self, vertex: int, depth: float, surface: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """First-touch point (3,) and inward direction (3,) at rest-mesh ``vertex`` of the current shape."""
        V = self.surface() if surface is None else surface
        n = vertex_normals(V, np.asarray(self.finger.faces))[vertex]
        return V[vertex].copy(), -n

    def solve(self, tendon_targets: np.ndarray, probe: tuple[np.ndarray, float] | None = None) -> EquilibriumResult:
        """Equilibrium for tendon pull-ins ``tendon_targets`` (t,) mm and an optional probe sphere."""
        fe = self.config.fem
        contacts = []
        if probe is not None:
            contacts.append(SphereContact(self.W_outer, np.asarray(probe[0], float), float(probe[1]),
                                          self.config.contact.stiffness))
        res = solve_equilibrium(self.body, self.x, self.free, self.cables, targets=tendon_targets,
                                tensions0=self.tensions, cable_stiffness=self.config.servo.tendon_stiffness,
                                contacts=contacts, tol_force=fe.tol_force, tol_length=fe.tol_length,
                                max_iter=fe.max_iter)
        if not res.converged:
            logger.debug("equilibrium not converged after %d iterations (residual %.3g N)",
                         res.iterations, res.residual)
        self.x, self.tensions = res.x, res.tensions
        return res

    def step(self, goal_ticks: np.ndarray, rng: np.random.Generator, probe_vertex: int | None = None,
             probe_depth: float = 0.0, contact_pose: tuple | None = None) -> TwinState:
        """Command the servos (and probe) and return the new quasi-static state.

        ``contact_pose`` = (first-touch point, inward direction) fixes the probe path of an episode.
        """
        goal = np.round(np.asarray(goal_ticks, dtype=float))
        targets = self.servo.tendon_targets(goal)
        probe = None
        cp = None
        if probe_vertex is not None and probe_depth > 0:
            if contact_pose is None:
                contact_pose = self.probe_pose(probe_vertex, probe_depth)
            cp, inward = contact_pose
            radius = self.config.contact.radius
            probe = (probe_centre(cp, inward, radius, probe_depth), radius)
        res = self.solve(targets, probe)
        readings = self.servo.encoder_readings(goal, self.tensions, rng)
        return TwinState(surface=self.surface(), tensions=self.tensions.copy(), servo_positions=readings,
                         probe=probe, contact_point=cp, contact_depth=float(probe_depth if probe else 0.0),
                         result=res)
