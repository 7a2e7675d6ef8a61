"""Finger-finger contact of a gripper (opt-in): the touching fingers solved together.

The gripper twin solves each finger against the grasped object alone; with
``GripperSimConfig.finger_contact.enabled`` the fingers that touch are solved in one Newton problem
(:func:`poe.sim.equilibrium.solve_equilibrium` on their stacked nodes): the sum of their FEM, tendon
and object energies plus a frictionless penalty between every pair (docs/gripper.md)::

    E_ij = k/2 sum_{p in outer points of i} max(0, -phi_j(p))^2      (and the same with i, j swapped)

``phi_j`` is the signed distance to finger j's deformed envelope (:attr:`poe.finger.Finger.envelope`,
watertight), negative inside; inside / outside is Open3D's ray vote, the closest triangle is Open3D's
and the distance is recomputed in float64 from its barycentric point ``c = sum_a beta_a V_a``. With
the outward normal ``n = (c - p) / |c - p|`` held fixed (Gauss-Newton), ``-phi = n . (c - p)`` is
linear in both fingers' nodes, so the force ``k (-phi) n`` on point p of i is returned exactly on
j's triangle (split by ``beta``): action equals reaction, and the Hessian ``k J^T J`` couples the two.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..validation import check_float
from .equilibrium import solve_equilibrium

__all__ = ["FingerContactConfig", "FingerPairContact", "envelope_embedding", "solve_coupled", "touching_groups"]

_RAYS = 5   # rays per inside / outside vote (as poe.sim.finger_contact)


@dataclass
class FingerContactConfig:
    """Opt-in finger-finger contact (``enabled``); ``stiffness`` N/mm per surface point (the object's
    and the arm probe's 5 N/mm); ``margin`` mm around a finger's bounding box within which the other
    fingers' points are tested; ``max_groups`` rounds of growing the set of touching fingers per step."""

    enabled: bool = False
    stiffness: float = 5.0
    margin: float = 1.0
    max_groups: int = 3

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise TypeError(f"FingerContactConfig.enabled: expected a bool, got {type(self.enabled).__name__}")
        check_float("FingerContactConfig.stiffness", self.stiffness)
        check_float("FingerContactConfig.margin", self.margin, minimum=0.0, strict=False)
        if not isinstance(self.max_groups, int) or self.max_groups < 1:
            raise ValueError(f"FingerContactConfig.max_groups: expected an int >= 1, got {self.max_groups!r}")


def _expand(W: sp.csr_matrix, dirs: np.ndarray, node_offset: int, n_dof: int) -> sp.csr_matrix:
    """Rows ``m`` of ``W`` (m, p) times direction ``dirs[m]`` (m, 3) as a (m, n_dof) matrix on the
    stacked dofs (node ``node_offset + c``, coordinate d -> column ``3 (node_offset + c) + d``)."""
    W = W.tocoo()
    rows = np.repeat(W.row, 3)
    cols = (3 * (node_offset + W.col))[:, None] + np.arange(3)
    vals = W.data[:, None] * dirs[W.row]
    return sp.csr_matrix((vals.ravel(), (rows, cols.ravel())), shape=(W.shape[0], n_dof))


def envelope_embedding(twin) -> tuple[sp.csr_matrix, np.ndarray]:
    """Finger ``twin``'s envelope vertices as ``W x + v0``: ``W`` (ne, p) csr (the full mesh's
    embedding rows; zero rows for the base disk) and ``v0`` (ne, 3) (the clamped base disk's rest
    vertices, zero elsewhere). Built once per twin (remembered on it)."""
    cached = getattr(twin, "_envelope_embedding", None)
    if cached is not None:
        return cached
    env = twin.finger.envelope
    shared = np.flatnonzero(env.full_ids >= 0)
    S = sp.csr_matrix((np.ones(len(shared)), (shared, np.arange(len(shared)))), shape=(len(env.vertices), len(shared)))
    W = (S @ twin.W_surface[env.full_ids[shared]]).tocsr()
    v0 = np.where((env.full_ids >= 0)[:, None], 0.0, env.vertices)
    twin._envelope_embedding = (W, v0)
    return W, v0


class FingerPairContact:
    """Penalty contact between every ordered pair of a group of fingers, on their stacked nodes.

    Parameters
    ----------
    twins : list of FingerTwin
        The group's fingers (node counts ``p_k``; the stacked ``x`` is (sum p_k, 3)).
    poses : list of MountingPose
        Their mounting poses (finger -> palm).
    stiffness, margin : float
        N/mm per point; mm of the bounding-box test.
    """

    def __init__(self, twins, poses, stiffness: float = 5.0, margin: float = 1.0):
        self.twins, self.poses = list(twins), list(poses)
        self.stiffness, self.margin = float(stiffness), float(margin)
        self.offsets = np.concatenate([[0], np.cumsum([len(t.nodes) for t in self.twins])]).astype(int)
        self.faces = np.asarray(self.twins[0].finger.envelope.faces, dtype=np.int64)
        self._env_rows = [envelope_embedding(t) for t in self.twins]
        self._cache = None

    def _palm(self, k: int, x: np.ndarray):
        """Finger k's outer points and envelope vertices in the palm frame, from stacked ``x``."""
        xs = x[self.offsets[k]:self.offsets[k + 1]]
        W, v0 = self._env_rows[k]
        return self.poses[k].to_palm(self.twins[k].W_outer @ xs), self.poses[k].to_palm(W @ xs + v0)

    def _contacts(self, x: np.ndarray):
        """Active point contacts at ``x``: list of (i, j, point ids (m,), faces (m, 3), beta (m, 3),
        n (m, 3) palm frame, pen (m,) mm) for i's points inside j."""
        import open3d as o3d

        x = np.asarray(x, dtype=np.float64)
        key = x.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        frames = [self._palm(k, x) for k in range(len(self.twins))]
        tri = o3d.core.Tensor(self.faces.astype(np.uint32))
        out = []
        for j, (_, V) in enumerate(frames):
            lo, hi = V.min(axis=0) - self.margin, V.max(axis=0) + self.margin
            scene = None
            for i, (P, _) in enumerate(frames):
                cand = np.flatnonzero(np.all((P >= lo) & (P <= hi), axis=1)) if i != j else np.zeros(0, int)
                if not cand.size:
                    continue
                if scene is None:
                    scene = o3d.t.geometry.RaycastingScene(nthreads=1) if _scene_takes_threads() else \
                        o3d.t.geometry.RaycastingScene()
                    scene.add_triangles(o3d.core.Tensor(V.astype(np.float32)), tri)
                q = o3d.core.Tensor(P[cand].astype(np.float32))
                inside = scene.compute_occupancy(q, nthreads=1, nsamples=_RAYS).numpy() > 0.5
                if not inside.any():
                    continue
                ids = cand[inside]
                cp = scene.compute_closest_points(o3d.core.Tensor(P[ids].astype(np.float32)), nthreads=1)
                f = self.faces[cp["primitive_ids"].numpy().astype(np.int64)]
                uv = cp["primitive_uvs"].numpy().astype(np.float64)
                beta = np.stack([1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=1)
                c = np.einsum("ma,mad->md", beta, V[f])
                d = c - P[ids]
                pen = np.linalg.norm(d, axis=1)
                fn = np.cross(V[f[:, 1]] - V[f[:, 0]], V[f[:, 2]] - V[f[:, 0]])   # fallback on the surface
                n = np.where(pen[:, None] > 1e-9, d / np.maximum(pen, 1e-12)[:, None],
                             fn / np.maximum(np.linalg.norm(fn, axis=1), 1e-12)[:, None])
                out.append((i, j, ids, f, beta, n, np.einsum("md,md->m", n, d)))
        self._cache = (key, out)
        return out

    def energy(self, x: np.ndarray) -> float:
        return float(sum(0.5 * self.stiffness * np.sum(np.maximum(c[6], 0.0) ** 2) for c in self._contacts(x)))

    def penetration(self, x: np.ndarray) -> np.ndarray:
        """(G, G) mm: the deepest outer point of finger i inside finger j (group order)."""
        G = len(self.twins)
        D = np.zeros((G, G))
        for i, j, *_, pen in self._contacts(x):
            D[i, j] = max(D[i, j], float(pen.max()))
        return D

    def force(self, x: np.ndarray) -> np.ndarray:
        """(G,) N: the magnitude of the total contact force of the other fingers on each finger."""
        F = np.zeros((len(self.twins), 3))
        for i, j, _, _, _, n, pen in self._contacts(x):
            f = self.stiffness * (np.maximum(pen, 0.0)[:, None] * n).sum(axis=0)
            F[i] -= f          # i's points pushed against n (out of j)
            F[j] += f          # the reaction on j's triangles
        return np.linalg.norm(F, axis=1)

    def _jacobian(self, x: np.ndarray):
        """Gap Jacobian (m, 3P) of ``-phi = n . (c - p)`` and the penetrations (m,)."""
        n_dof = 3 * int(self.offsets[-1])
        J, pens = [], []
        for i, j, ids, f, beta, n, pen in self._contacts(x):
            ni = n @ self.poses[i].rotation          # R_i^T n per row
            nj = n @ self.poses[j].rotation
            Wp = self.twins[i].W_outer[ids]
            We = self._env_rows[j][0]
            Wc = sum(sp.diags(beta[:, a]) @ We[f[:, a]] for a in range(3))
            J.append(_expand(Wc, nj, self.offsets[j], n_dof) - _expand(Wp, ni, self.offsets[i], n_dof))
            pens.append(pen)
        if not J:
            return None, None
        return sp.vstack(J).tocsr(), np.concatenate(pens)

    def gradient_hessian(self, x: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
        """dE/dx (3P,) and the Gauss-Newton Hessian ``k J^T J`` (3P, 3P) on the active points."""
        n_dof = 3 * int(self.offsets[-1])
        J, pen = self._jacobian(x)
        if J is None:
            return np.zeros(n_dof), sp.csr_matrix((n_dof, n_dof))
        a = pen > 0
        J, pen = J[np.flatnonzero(a)], pen[a]
        return self.stiffness * (J.T @ pen), (self.stiffness * (J.T @ J)).tocsr()


_THREADS = None


def _scene_takes_threads() -> bool:
    global _THREADS
    if _THREADS is None:
        import open3d as o3d

        try:
            o3d.t.geometry.RaycastingScene(nthreads=1)
            _THREADS = True
        except TypeError:
            _THREADS = False
    return _THREADS


class _Stacked:
    """Several fingers' FEM bodies as one body on stacked nodes (energy, forces, block tangent)."""

    def __init__(self, bodies, offsets):
        self.bodies, self.offsets = list(bodies), offsets

    def _parts(self, x):
        return [x[self.offsets[k]:self.offsets[k + 1]] for k in range(len(self.bodies))]

    def energy(self, x):
        return float(sum(b.energy(xs) for b, xs in zip(self.bodies, self._parts(x))))

    def min_jacobian(self, x):
        return min(b.min_jacobian(xs) for b, xs in zip(self.bodies, self._parts(x)))

    def gradient_hessian(self, x, hessian=True, project=False):
        gh = [b.gradient_hessian(np.ascontiguousarray(xs), hessian=hessian, project=project)
              for b, xs in zip(self.bodies, self._parts(x))]
        g = np.concatenate([a for a, _ in gh])
        return g, (sp.block_diag([h for _, h in gh], format="csr") if hessian else None)


class _Slice:
    """A cable or contact term of finger k seen on the stacked nodes (zero elsewhere)."""

    def __init__(self, term, offsets, k):
        self.term, self.lo, self.hi = term, int(offsets[k]), int(offsets[k + 1])
        self.n = 3 * int(offsets[-1])
        self.rest_length = getattr(term, "rest_length", None)

    def _x(self, x):
        return np.ascontiguousarray(x[self.lo:self.hi])

    def length(self, x):
        return self.term.length(self._x(x))

    def energy(self, x):
        return self.term.energy(self._x(x))

    def gradient_hessian(self, x):
        g, H = self.term.gradient_hessian(self._x(x))
        a, n = 3 * self.lo, self.n
        G = np.zeros(n)
        G[a:a + len(g)] = g
        H = sp.csr_matrix(H)   # shifted by a rows and columns into the (n, n) stacked matrix
        indptr = np.concatenate([np.zeros(a, H.indptr.dtype), H.indptr, np.full(n - a - H.shape[0], H.indptr[-1])])
        return G, sp.csr_matrix((H.data, H.indices + a, indptr), shape=(n, n))


def solve_coupled(twins, poses, x0s, targets, object_contacts, cfg: FingerContactConfig):
    """Equilibrium of a group of touching fingers solved together.

    ``x0s[k]`` (p_k, 3) start, ``targets[k]`` (t,) tendon pull-ins incl. preload, ``object_contacts[k]``
    an :class:`~poe.sim.grasp.ObjectContact` or None. Returns (list of (p_k, 3) x, list of (t,)
    tensions, result, the :class:`FingerPairContact`).
    """
    pair = FingerPairContact(twins, poses, cfg.stiffness, cfg.margin)
    off = pair.offsets
    body = _Stacked([t.body for t in twins], off)
    cables = [_Slice(c, off, k) for k, t in enumerate(twins) for c in t.cables]
    contacts = [_Slice(c, off, k) for k, c in enumerate(object_contacts) if c is not None] + [pair]
    fe = twins[0].config.fem
    stiff = np.concatenate([np.broadcast_to(np.asarray(t.config.servo.tendon_stiffness, float), (len(t.cables),))
                            for t in twins])
    res = solve_equilibrium(body, np.concatenate(x0s), np.concatenate([t.free for t in twins]), cables,
                            targets=np.concatenate(targets), cable_stiffness=stiff, contacts=contacts,
                            tol_force=fe.tol_force, tol_length=fe.tol_length, max_iter=fe.max_iter)
    xs = [res.x[off[k]:off[k + 1]].copy() for k in range(len(twins))]
    m = np.cumsum([0] + [len(t.cables) for t in twins])
    return xs, [res.tensions[m[k]:m[k + 1]].copy() for k in range(len(twins))], res, pair


def touching_groups(pair: FingerPairContact, x: np.ndarray, members) -> list[list[int]]:
    """Connected groups (finger indices ``members[k]``) of fingers touching at stacked ``x``, size >= 2."""
    D = pair.penetration(x)
    D = np.maximum(D, D.T) > 0
    seen, groups = set(), []
    for a in range(len(D)):
        if a in seen or not D[a].any():
            continue
        stack, comp = [a], set()
        while stack:
            b = stack.pop()
            if b in comp:
                continue
            comp.add(b)
            stack += [c for c in np.flatnonzero(D[b]) if c not in comp]
        seen |= comp
        groups.append(sorted(int(members[c]) for c in comp))
    return groups
