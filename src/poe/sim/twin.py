"""The finger twin: FEM body, nylon tendons, servo play with capstan friction and the arm's probe."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from ..finger import Finger, finger_from_config
from .camera import vertex_normals
from .config import SimConfig
from .contact import ProbeContact
from .embedding import embed_points
from .equilibrium import EquilibriumResult, solve_equilibrium
from .fem import ElasticBody
from .servo import ServoModel
from .tendons import Cable, tendon_preload

logger = logging.getLogger(__name__)

__all__ = ["FingerTwin", "TwinState", "Probe", "tendon_preload", "element_moduli"]


def element_moduli(config: SimConfig, nodes: np.ndarray, tets: np.ndarray, length: float):
    """The solver's Young's modulus (MPa): a float, or (q,) per element with a stiffer tip (opt-in).

    ``youngs_modulus * stiffness_correction``, times ``fem.tip_stiffness_factor`` for the elements
    whose centroid lies within ``fem.tip_stiff_length`` of the tip at ``length`` mm.
    """
    fe = config.fem
    E = fe.youngs_modulus * fe.stiffness_correction
    if fe.tip_stiffness_factor == 1.0:
        return E
    z = np.asarray(nodes)[np.asarray(tets)][:, :, 2].mean(axis=1)
    return np.where(z >= length - fe.tip_stiff_length, E * fe.tip_stiffness_factor, E)


@dataclass
class Probe:
    """The arm's rigid end-effector: all points within ``radius`` of the segment ``a``-``b`` (mm).

    ``a == b`` is a sphere of centre ``a``.
    """

    a: np.ndarray
    b: np.ndarray
    radius: float

    @classmethod
    def sphere(cls, centre: np.ndarray, radius: float) -> "Probe":
        c = np.asarray(centre, dtype=float)
        return cls(c.copy(), c.copy(), float(radius))

    @property
    def centre(self) -> np.ndarray:
        """Midpoint (3,) of the axis."""
        return 0.5 * (np.asarray(self.a) + np.asarray(self.b))

    def moved(self, offset: np.ndarray) -> "Probe":
        """The same probe translated by ``offset`` (3,) mm."""
        o = np.asarray(offset, dtype=float)
        return Probe(np.asarray(self.a) + o, np.asarray(self.b) + o, self.radius)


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
    probe : Probe or None
        The end-effector where it ended (after any force-limited back-off).
    contact_force : float
        Magnitude of the probe's force on the finger (N; 0 without contact).
    penetration : float
        Deepest surface point inside the probe (mm).
    backoff : float
        How far the compliant arm stopped short of the commanded probe position (mm).
    result : EquilibriumResult
    """

    surface: np.ndarray
    tensions: np.ndarray
    servo_positions: np.ndarray
    probe: Probe | None
    contact_force: float
    penetration: float
    backoff: float
    result: EquilibriumResult


class FingerTwin:
    """Mechanics of the POE finger on a coarse tet mesh with the rest surface embedded.

    The tendons' length offsets at the centre pose (:attr:`preload`, mm, (t,)) are drawn once from
    ``config.servo.tendon_preload`` with the dataset seed.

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
        self.body = ElasticBody(nodes, tets, element_moduli(config, nodes, tets, self.finger.config.length),
                                fe.poisson_ratio)
        clamp = self.finger.config.base_clamp_height + 1e-6
        self.free = np.repeat(nodes[:, 2] > clamp, 3)
        self.cables = [Cable(nodes, tets, p, anchor_radius=fe.anchor_radius) for p in self.finger.tendon_paths]
        self.W_surface = embed_points(nodes, tets, np.asarray(self.finger.vertices))
        self.W_outer = self.W_surface[np.asarray(self.finger.outer_ids)]
        self.servo = ServoModel(config.servo, self.finger.servo_tendons, len(self.cables))
        self.preload = tendon_preload(config)
        self.reset()

    def reset(self) -> None:
        """Rest shape, tendons at their centre-pose offsets, play relaxed."""
        self.x = self.nodes.copy()
        self.tensions = np.zeros(len(self.cables))
        self.servo.reset()

    def surface(self, x: np.ndarray | None = None) -> np.ndarray:
        """Deformed rest-mesh vertices (n, 3) for node positions ``x`` (default: current)."""
        return self.W_surface @ (self.x if x is None else x)

    def bends(self, x: np.ndarray | None = None) -> np.ndarray:
        """Bend (t,) rad of each tendon channel beyond its rest bend."""
        x = self.x if x is None else x
        return np.array([c.bend(x) - c.rest_bend for c in self.cables])

    def probe_pose(self, vertex: int, surface: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Point (3,) and inward normal (3,) at rest-mesh ``vertex`` of the current (or given) shape."""
        V = self.surface() if surface is None else surface
        n = vertex_normals(V, np.asarray(self.finger.faces))[vertex]
        return V[vertex].copy(), -n

    def contact(self, probe: Probe) -> ProbeContact:
        """The penalty contact term of ``probe`` on the outer surface."""
        return ProbeContact(self.W_outer, np.asarray(probe.a, float), np.asarray(probe.b, float), float(probe.radius),
                            self.config.contact.stiffness)

    def solve(self, tendon_targets: np.ndarray, probe: Probe | None = None) -> EquilibriumResult:
        """Equilibrium for tendon pull-ins ``tendon_targets`` (t,) mm and an optional probe."""
        fe = self.config.fem
        contacts = [] if probe is None else [self.contact(probe)]
        res = solve_equilibrium(self.body, self.x, self.free, self.cables, targets=tendon_targets + self.preload,
                                cable_stiffness=self.config.servo.tendon_stiffness, contacts=contacts,
                                tol_force=fe.tol_force, tol_length=fe.tol_length, max_iter=fe.max_iter)
        if not res.converged:
            logger.debug("equilibrium not converged after %d iterations (residual %.3g N)",
                         res.iterations, res.residual)
        self.x, self.tensions = res.x, res.tensions
        return res

    def _limited(self, targets, probe: Probe, limit: float, retreat: np.ndarray, max_back: float):
        """Solve with ``probe`` backed off along ``retreat`` until its force is at most ``limit``.

        The arm's compliant controller: regula falsi on the back-off in [0, max_back] aiming at
        0.95 * limit, accepting a force in [0.85, 1] * limit; returns (result, probe, back-off).
        """
        x0 = self.x.copy()
        res = self.solve(targets, probe)
        f_hi = self.contact(probe).force(self.x)
        if f_hi <= limit:
            return res, probe, 0.0
        lo, hi = max_back, 0.0        # back-offs: lo is feasible (low force), hi is not
        self.x = x0.copy()
        p_lo = probe.moved(retreat * lo)
        res_lo = self.solve(targets, p_lo)
        f_lo, x_lo = self.contact(p_lo).force(self.x), self.x.copy()
        for _ in range(4):
            if f_lo >= 0.85 * limit:
                break
            t = (f_hi - 0.95 * limit) / max(f_hi - f_lo, 1e-9)
            b = hi + (lo - hi) * float(np.clip(t, 0.05, 0.95))
            p_b = probe.moved(retreat * b)
            res_b = self.solve(targets, p_b)
            f_b = self.contact(p_b).force(self.x)
            if f_b <= limit:
                lo, f_lo, res_lo, p_lo, x_lo = b, f_b, res_b, p_b, self.x.copy()
            else:
                hi, f_hi = b, f_b
        self.x, self.tensions = x_lo, res_lo.tensions
        return res_lo, p_lo, lo

    def step(self, goal_ticks: np.ndarray, rng: np.random.Generator, probe: Probe | None = None,
             force_limit: float | None = None, retreat: np.ndarray | None = None, max_back: float = 0.0) -> TwinState:
        """Command the servos (and the arm's probe) and return the new quasi-static state.

        Parameters
        ----------
        goal_ticks : (2,) float
        rng : numpy Generator
            Encoder noise.
        probe : Probe, optional
            Where the arm commands the end-effector.
        force_limit : float, optional
            The arm stops short along ``retreat`` (unit (3,), the approach reversed) by up to
            ``max_back`` mm so that the probe force stays at or below this (N).
        """
        goal = np.round(np.asarray(goal_ticks, dtype=float))
        targets = self.servo.tendon_targets(goal, self.tensions, self.bends())
        backoff = 0.0
        if probe is not None and force_limit is not None and retreat is not None:
            res, probe, backoff = self._limited(targets, probe, force_limit, np.asarray(retreat, float), max_back)
        else:
            res = self.solve(targets, probe)
        force, pen = 0.0, 0.0
        if probe is not None:
            c = self.contact(probe)
            force, pen = c.force(self.x), c.penetration(self.x)
        readings = self.servo.encoder_readings(goal, self.tensions, rng)
        return TwinState(surface=self.surface(), tensions=self.tensions.copy(), servo_positions=readings,
                         probe=probe, contact_force=force, penetration=pen, backoff=backoff, result=res)
