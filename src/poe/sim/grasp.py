"""The grasped rigid object of a gripper: a sphere, cylinder or box the fingers close on.

The arm's probe (:class:`poe.sim.contact.ProbeContact`) generalises to any rigid body given by a
signed distance ``phi(p)`` (negative inside) with outward unit gradient ``n(p)``: the penalty
energy ``k/2 sum_i max(0, -phi(p_i))^2`` over the embedded outer-surface points, frictionless,
with the Gauss-Newton Hessian ``k n n^T`` -- for a sphere exactly the probe's term (tested).
The object is given in the palm frame and seen by each finger through its mounting pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import scipy.sparse as sp

from ..config import OMIT_IF_DEFAULT
from ..finger.gripper import MountingPose
from ..validation import check_choice, check_float, check_range
from .tendons import block_diagonal

__all__ = ["GraspConfig", "GraspObject", "ObjectContact", "sample_object", "plan_grasp", "SHAPES"]

SHAPES = ("sphere", "cylinder", "box")


@dataclass
class GraspConfig:
    """The objects a gripper dataset grasps (palm frame, mm).

    Each trajectory holds one object with probability ``probability`` (else the fingers move in
    free air); its shape is drawn from ``shapes``, its size from ``size`` (sphere / cylinder
    radius, box half-edge), a cylinder's half-length and a box's other half-edges from
    ``aspect`` x size, its centre on the palm axis at a height in ``height`` plus a lateral offset
    of up to ``offset`` mm, and its orientation uniformly at random. Poses that touch a rest
    finger are redrawn (up to 50 times, then the trajectory has no object), so contact starts
    when the fingers bend onto it. ``stiffness`` is the penalty stiffness per surface point. With an
object the servo waypoints close the fingers: each waypoint's bending direction lies within
``close_spread_deg`` of the palm axis (the finger's local +x), its magnitude as in free trajectories
(:func:`plan_grasp`). ``report_interpenetration``: measure how deep the fingers pass through each
other (they are solved independently) and store it in ``grasp.npz`` (``interpenetration``).
    """

    probability: float = 0.8
    shapes: tuple[str, ...] = SHAPES
    size: tuple[float, float] = (8.0, 16.0)
    aspect: tuple[float, float] = (0.8, 2.0)
    height: tuple[float, float] = (50.0, 100.0)
    offset: float = 8.0
    clearance: float = 1.0            # mm between the object and every rest finger
    stiffness: float = 5.0            # N/mm per surface point, as the arm's probe
    close_spread_deg: float = 60.0    # with an object, waypoints bend within +- this of inward
    # opt-in: measure finger-finger interpenetration (poe.sim.finger_contact) into grasp.npz; left
    # out of the config (and its hash) while False, so existing datasets keep their hash
    report_interpenetration: bool = field(default=False, metadata={OMIT_IF_DEFAULT: True})

    def __post_init__(self) -> None:
        check_float("GraspConfig.probability", self.probability, minimum=0.0, strict=False, maximum=1.0)
        self.shapes = tuple(self.shapes)
        if not self.shapes:
            raise ValueError("GraspConfig.shapes: expected at least one of sphere, cylinder, box, got ()")
        for s in self.shapes:
            check_choice("GraspConfig.shapes", s, SHAPES)
        for name in ("size", "aspect", "height"):
            check_range(f"GraspConfig.{name}", getattr(self, name))
        check_float("GraspConfig.size", self.size[0])
        check_float("GraspConfig.offset", self.offset, minimum=0.0, strict=False)
        check_float("GraspConfig.clearance", self.clearance, minimum=0.0, strict=False)
        check_float("GraspConfig.stiffness", self.stiffness)
        check_float("GraspConfig.close_spread_deg", self.close_spread_deg, minimum=0.0, strict=False, maximum=180.0)


@dataclass
class GraspObject:
    """A rigid object in the palm frame.

    Attributes
    ----------
    shape : {"sphere", "cylinder", "box"}
    centre : (3,) float
    rotation : (3, 3) float
        Object frame -> palm frame (a cylinder's axis is the object's z).
    half_extents : (3,) float
        Sphere: (r, r, r); cylinder: (r, r, half-length); box: half-edges.
    """

    shape: str
    centre: np.ndarray
    rotation: np.ndarray
    half_extents: np.ndarray

    def signed_distance(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``phi`` (k,) mm (negative inside) and the outward unit gradient (k, 3) at palm points (k, 3)."""
        q = (np.asarray(points, dtype=float) - self.centre) @ self.rotation
        h = np.asarray(self.half_extents, dtype=float)
        if self.shape == "sphere":
            r = np.linalg.norm(q, axis=1)
            g = q / np.maximum(r, 1e-12)[:, None]
            return r - h[0], g @ self.rotation.T
        if self.shape == "cylinder":
            rho = np.hypot(q[:, 0], q[:, 1])
            radial = np.zeros_like(q)
            radial[:, :2] = q[:, :2] / np.maximum(rho, 1e-12)[:, None]
            radial[rho < 1e-12, 0] = 1.0   # on the axis: any radial direction
            axial = np.zeros_like(q)
            axial[:, 2] = np.sign(q[:, 2]) + (q[:, 2] == 0)
            d = np.stack([rho - h[0], np.abs(q[:, 2]) - h[2]], axis=1)
            phi, grad = _box_like(d, np.stack([radial, axial], axis=1))
            return phi, grad @ self.rotation.T
        d = np.abs(q) - h
        dirs = np.eye(3)[None, :, :] * (np.sign(q) + (q == 0))[:, :, None]
        phi, grad = _box_like(d, dirs)
        return phi, grad @ self.rotation.T

    def in_finger_frame(self, pose: MountingPose) -> "GraspObject":
        """The same object in a finger's frame."""
        return GraspObject(self.shape, pose.to_finger(self.centre), pose.rotation.T @ self.rotation,
                           np.asarray(self.half_extents, float))


def _box_like(d: np.ndarray, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance and gradient of an intersection of slabs: ``d`` (k, a) per-axis excess,
    ``dirs`` (k, a, 3) the outward direction of each axis."""
    pos = np.maximum(d, 0.0)
    out = np.linalg.norm(pos, axis=1)
    inside = out == 0
    g_out = np.einsum("ka,kad->kd", pos, dirs) / np.maximum(out, 1e-12)[:, None]
    j = np.argmax(d, axis=1)
    g_in = dirs[np.arange(len(d)), j]
    phi = np.where(inside, d.max(axis=1), out)
    grad = np.where(inside[:, None], g_in, g_out)
    return phi, grad


@dataclass
class ObjectContact:
    """Penalty contact of a rigid :class:`GraspObject` (in the finger's frame) on embedded points.

    Same interface as :class:`poe.sim.contact.ProbeContact` (``energy``, ``gradient_hessian``,
    ``force``, ``force_vector``, ``penetration``). ``W`` (k, p) embeds the points in the nodes.
    """

    W: sp.csr_matrix
    obj: GraspObject
    stiffness: float = 5.0

    def _gaps(self, x: np.ndarray):
        phi, n = self.obj.signed_distance(self.W @ x)
        pen = -phi
        return n, pen, np.flatnonzero(pen > 0)

    def energy(self, x: np.ndarray) -> float:
        _, pen, active = self._gaps(x)
        return float(0.5 * self.stiffness * np.sum(pen[active] ** 2))

    def force_vector(self, x: np.ndarray) -> np.ndarray:
        """Total force (3,) N of the object on the finger (finger frame)."""
        n, pen, active = self._gaps(x)
        return (self.stiffness * pen[active, None] * n[active]).sum(axis=0) if active.size else np.zeros(3)

    def force(self, x: np.ndarray) -> float:
        return float(np.linalg.norm(self.force_vector(x)))

    def penetration(self, x: np.ndarray) -> float:
        _, pen, active = self._gaps(x)
        return float(pen[active].max()) if active.size else 0.0

    def deepest_point(self, x: np.ndarray) -> np.ndarray | None:
        """The surface point (3,) deepest inside the object (None without contact)."""
        p = self.W @ x
        phi, _ = self.obj.signed_distance(p)
        return None if phi.min() >= 0 else p[int(np.argmin(phi))].copy()

    def gradient_hessian(self, x: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
        """dE/dx (3p,) and the Gauss-Newton Hessian (3p, 3p)."""
        n, pen, active = self._gaps(x)
        n_dof = 3 * self.W.shape[1]
        if not active.size:
            return np.zeros(n_dof), sp.csr_matrix((n_dof, n_dof))
        na = n[active]
        Wk = sp.kron(self.W[active], sp.identity(3, format="csr"), format="csr")
        grad = Wk.T @ (-self.stiffness * pen[active, None] * na).ravel()
        H = Wk.T @ block_diagonal(self.stiffness * na[:, :, None] * na[:, None, :]) @ Wk
        return grad, H.tocsr()


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def sample_object(cfg: GraspConfig, rng: np.random.Generator, rest_surfaces: list[np.ndarray]) -> GraspObject | None:
    """Draw one object clear of every rest finger surface (palm-frame points, each (n_i, 3)); None: no object."""
    if rng.uniform() >= cfg.probability:
        return None
    pts = np.concatenate(rest_surfaces)
    for _ in range(50):
        shape = cfg.shapes[int(rng.integers(len(cfg.shapes)))]
        s = rng.uniform(*cfg.size)
        a = rng.uniform(*cfg.aspect, 2)
        half = {"sphere": [s, s, s], "cylinder": [s, s, s * a[0]], "box": [s, s * a[0], s * a[1] / 2]}[shape]
        ang = rng.uniform(0, 2 * np.pi)
        off = cfg.offset * np.sqrt(rng.uniform())
        centre = np.array([off * np.cos(ang), off * np.sin(ang), rng.uniform(*cfg.height)])
        obj = GraspObject(shape, centre, _random_rotation(rng), np.asarray(half, float))
        if obj.signed_distance(pts)[0].min() >= cfg.clearance:
            return obj
    return None


def plan_grasp(cfg, n_samples: int, rng: np.random.Generator, spread_deg: float) -> list:
    """Servo steps (``poe.sim.trajectories.Step``) of a finger closing on an object: waypoints with
    rotation magnitude as :func:`~poe.sim.trajectories.plan_trajectory` (uniform over the disk of
    ``max_angle``) and bending direction uniform within ``spread_deg`` of the finger's +x (inward;
    servo 0 pulls the +x tendon on positive rotation)."""
    from .servo import mm_to_ticks
    from .trajectories import Step

    sc, tc = cfg.servo, cfg.trajectory
    max_mm = np.radians(sc.max_angle_deg) * sc.pulley_radius
    steps, current, t = [], np.zeros(2), 0.0
    spread = np.radians(spread_deg)
    while len(steps) < n_samples:
        r = max_mm * np.sqrt(rng.random())
        phi = rng.uniform(-spread, spread)
        target = np.array([r * np.cos(phi), r * np.sin(phi)])
        n_move = int(rng.integers(tc.steps_per_move[0], tc.steps_per_move[1] + 1))
        for k in range(1, n_move + 1):
            t += tc.dt
            steps.append(Step(goal_ticks=mm_to_ticks(current + (target - current) * k / n_move, sc), time=t))
        current = target
    return steps[:n_samples]
