"""The POE finger: one object describing the robot, shared by the twin, the models and the collector."""

from __future__ import annotations

import functools
import json
import logging
from dataclasses import dataclass, field

import numpy as np

from ..config import config_from_dict, config_hash, config_to_dict
from .config import FingerConfig
from .mesh_checks import check_surface_mesh
from .profile import cavity_radius, outer_radius
from .surface import envelope_mesh, surface_mesh

logger = logging.getLogger(__name__)

__all__ = ["Envelope", "Finger", "default_finger", "finger_from_config"]


@dataclass(frozen=True, eq=False)
class Envelope:
    """The finger's outer envelope: outer wall and tip closed by a flat base disk, no cavity.

    This is the watertight mesh that POE-M deforms with ARAP. The cavity wall of the full mesh
    joins the outside only through the clamped base, so surface ARAP driven by outside key points
    could never move it; the envelope leaves it out. Its outer-wall and tip vertices are exactly
    the full mesh's ``outer_ids`` vertices.

    Attributes
    ----------
    vertices : (ne, 3) float64
    faces : (me, 3) int64
    base_ids : (be,) int64
        Envelope vertices on the base plane (clamped).
    keypoint_ids : (7,) int64
        Envelope vertex of each marker.
    full_ids : (ne,) int64
        The full-mesh vertex of each envelope vertex, ``-1`` for base-disk vertices that the full
        mesh does not have (they sit in the clamped base plane).
    """

    vertices: np.ndarray
    faces: np.ndarray
    base_ids: np.ndarray
    keypoint_ids: np.ndarray
    full_ids: np.ndarray

    def from_full(self, full_vertices: np.ndarray) -> np.ndarray:
        """Envelope vertices (ne, 3) of a deformed full mesh ``full_vertices`` (n, 3).

        Base-disk vertices keep their rest positions (the base is clamped).
        """
        V = np.asarray(full_vertices)
        out = np.array(self.vertices, dtype=np.result_type(V.dtype, np.float64))
        shared = self.full_ids >= 0
        out[shared] = V[self.full_ids[shared]]
        return out


def _on_outer_surface(cfg: FingerConfig, height: float, angle_deg: float) -> np.ndarray:
    a = np.radians(angle_deg)
    r = float(outer_radius(cfg, height))
    return np.array([r * np.cos(a), r * np.sin(a), height])


@dataclass(frozen=True, eq=False)
class Finger:
    """The POE finger model (mm, base frame: +z along the finger, base plane z = 0).

    Build it with :func:`finger_from_config` (cached) or :func:`default_finger`.

    Attributes
    ----------
    config : FingerConfig
    vertices : (n, 3) float64
        Rest surface mesh vertices (outer wall, tip, base annulus and cavity wall).
    faces : (m, 3) int64
        Outward-oriented triangles; the mesh is watertight and manifold.
    base_ids : (b,) int64
        Vertices of the clamped base (z <= ``config.base_clamp_height``).
    keypoint_ids : (7,) int64
        The mesh vertex of each red marker; ``keypoint_positions = vertices[keypoint_ids]``.
    outer_ids : (o,) int64
        Vertices on the outside of the finger (outer wall and tip; what a camera can see).
    tendon_paths : (t, k, 3) float64
        Channel centre lines from the base (z = 0) to the anchor, ``tendon_depth`` below the surface.
        Tendon 0 is at angle 0 (+x), 1 at +y, 2 at -x, 3 at -y.
    mic_positions : (6, 3) float64
        Microphone centres, mid-wall (index 0 is mic1, nearest the speaker).
    mic_normals : (6, 3) float64
        Outward radial unit vectors at the microphones.
    speaker_position : (3,) float64
        The speaker at the cavity opening on the axis.
    """

    config: FingerConfig
    vertices: np.ndarray
    faces: np.ndarray
    base_ids: np.ndarray
    keypoint_ids: np.ndarray
    outer_ids: np.ndarray
    tendon_paths: np.ndarray
    mic_positions: np.ndarray
    mic_normals: np.ndarray
    speaker_position: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_keypoints(self) -> int:
        return len(self.keypoint_ids)

    @property
    def n_mics(self) -> int:
        return len(self.mic_positions)

    @property
    def keypoint_positions(self) -> np.ndarray:
        """(7, 3) float64: rest positions of the key-point markers."""
        return self.vertices[self.keypoint_ids]

    @property
    def servo_tendons(self) -> tuple[tuple[int, int], ...]:
        """For each servo, the (pulled on positive rotation, pulled on negative rotation) tendon ids."""
        if self.config.tendon_count == 4:
            return ((0, 2), (1, 3))
        return ((0, 1),)

    @property
    def hash(self) -> str:
        """Short hash of the geometry config (cache key)."""
        return config_hash(self.config)

    def outer_radius(self, z: np.ndarray | float) -> np.ndarray:
        """Outer radius (mm) at heights ``z``."""
        return outer_radius(self.config, z)

    def cavity_radius(self, z: np.ndarray | float) -> np.ndarray:
        """Cavity radius (mm) at heights ``z``; 0 where the finger is solid."""
        return cavity_radius(self.config, z)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether ``points`` (k, 3) lie inside the silicone (between cavity and outer wall).

        Returns
        -------
        (k,) bool
        """
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points: expected shape (k, 3), got {p.shape}")
        r = np.hypot(p[:, 0], p[:, 1])
        z = p[:, 2]
        return (z >= 0) & (z <= self.config.length) & (r < self.outer_radius(z)) & (r > self.cavity_radius(z))

    def to_metadata(self) -> str:
        """The finger config as a JSON string (stored in datasets and checkpoints)."""
        return json.dumps(config_to_dict(self.config))

    @staticmethod
    def from_metadata(text: str) -> "Finger":
        """Inverse of :meth:`to_metadata`."""
        return finger_from_config(config_from_dict(FingerConfig, json.loads(text)))

    @functools.cached_property
    def envelope(self) -> Envelope:
        """The outer envelope mesh (see :class:`Envelope`), built on first use."""
        from scipy.spatial import cKDTree

        E, G = envelope_mesh(self.config)
        check_surface_mesh(E, G)
        dist, idx = cKDTree(self.vertices).query(E)
        full_ids = np.where(dist < 1e-9, idx, -1).astype(np.int64)
        if np.any(full_ids[E[:, 2] > 1e-9] < 0):
            raise RuntimeError("envelope and full mesh disagree on the outer wall")  # a poe bug
        inv = {int(f): k for k, f in enumerate(full_ids) if f >= 0}
        kp = np.array([inv[int(i)] for i in self.keypoint_ids], dtype=np.int64)
        base = np.flatnonzero(E[:, 2] <= self.config.base_clamp_height + 1e-9)
        for arr in (E, G, base, kp, full_ids):
            arr.setflags(write=False)
        return Envelope(vertices=E, faces=G, base_ids=base, keypoint_ids=kp, full_ids=full_ids)

    def outer_face_mask(self) -> np.ndarray:
        """(m,) bool: faces whose three vertices are all on the outer wall or tip."""
        outer = np.zeros(self.n_vertices, bool)
        outer[self.outer_ids] = True
        return outer[self.faces].all(axis=1)

    def surface_samples(self, n: int = 8000, *, outer_only: bool = True, seed: int = 0):
        """Fixed (face_ids (n,), barycentric (n, 3)) samples of the rest surface.

        Apply them to any deformed vertex array with :meth:`sample_surface`.
        """
        from .sampling import surface_sample_coords

        mask = self.outer_face_mask() if outer_only else None
        return surface_sample_coords(self.vertices, self.faces, n, face_mask=mask, seed=seed)

    def sample_surface(self, vertices: np.ndarray, samples) -> np.ndarray:
        """Dense surface points (n, 3) of a deformed copy ``vertices`` (v, 3) of the rest mesh."""
        from .sampling import apply_surface_samples

        V = np.asarray(vertices)
        if V.shape[-2:] != (self.n_vertices, 3):
            raise ValueError(f"vertices: expected shape ({self.n_vertices}, 3), got {V.shape}")
        return apply_surface_samples(V, self.faces, *samples)

    def volume_mesh(self, edge_length: float = 6.0):
        """Tetrahedral volume mesh of the same outer surface, for FEM (needs ``poe[sim]``).

        Returns ``(nodes (p, 3) float64, tets (q, 4) int64)``, cached on disk.
        """
        from .volume import volume_mesh

        return volume_mesh(self.config, edge_length=edge_length)


def _build(cfg: FingerConfig) -> Finger:
    V, F = surface_mesh(cfg)
    check_surface_mesh(V, F)
    base_ids = np.flatnonzero(V[:, 2] <= cfg.base_clamp_height + 1e-9)
    # Outer side: vertices not on the cavity wall and not on the base plane.
    r = np.hypot(V[:, 0], V[:, 1])
    on_cavity = (V[:, 2] <= cfg.cavity_depth + 1e-9) & (np.abs(r - cavity_radius(cfg, V[:, 2])) < 1e-6)
    on_cavity |= (V[:, 2] > 1e-9) & (r < cavity_radius(cfg, V[:, 2]) + 1e-6) & (V[:, 2] <= cfg.cavity_depth + 1e-9)
    outer_ids = np.flatnonzero(~on_cavity & (V[:, 2] > 1e-9))
    outer_v = V[outer_ids]
    kp = []
    for h, a in zip(cfg.marker_heights, cfg.marker_angles):
        target = _on_outer_surface(cfg, h, a)
        kp.append(outer_ids[np.argmin(np.linalg.norm(outer_v - target, axis=1))])
    keypoint_ids = np.asarray(kp, dtype=np.int64)
    if len(np.unique(keypoint_ids)) != len(keypoint_ids):
        raise ValueError("FingerConfig: two markers map to the same mesh vertex; space them further apart")
    # Tendon channels.
    z = np.linspace(0.0, cfg.tendon_anchor_height, 41)
    rt = outer_radius(cfg, z) - cfg.tendon_depth
    paths = []
    for t in range(cfg.tendon_count):
        a = 2 * np.pi * t / cfg.tendon_count
        paths.append(np.stack([rt * np.cos(a), rt * np.sin(a), z], axis=1))
    # Microphones mid-wall.
    mh = np.asarray(cfg.mic_heights)
    ma = np.radians(cfg.mic_angles)
    mr = 0.5 * (outer_radius(cfg, mh) + cavity_radius(cfg, mh))
    normals = np.stack([np.cos(ma), np.sin(ma), np.zeros_like(ma)], axis=1)
    mics = np.stack([mr * np.cos(ma), mr * np.sin(ma), mh], axis=1)
    for arr in (V, F, base_ids, keypoint_ids, outer_ids, mics, normals):
        arr.setflags(write=False)
    tp = np.asarray(paths)
    tp.setflags(write=False)
    finger = Finger(config=cfg, vertices=V, faces=F, base_ids=base_ids, keypoint_ids=keypoint_ids,
                    outer_ids=outer_ids, tendon_paths=tp, mic_positions=mics, mic_normals=normals)
    logger.debug("built finger mesh: %d vertices, %d faces", len(V), len(F))
    return finger


@functools.lru_cache(maxsize=16)
def _cached(key: str) -> Finger:
    return _build(config_from_dict(FingerConfig, json.loads(key)))


def finger_from_config(cfg: FingerConfig | None = None) -> Finger:
    """The :class:`Finger` for ``cfg`` (default geometry if None), built once and cached.

    The arrays of the returned object are read-only; copy before modifying.
    """
    cfg = FingerConfig() if cfg is None else cfg
    return _cached(json.dumps(config_to_dict(cfg), sort_keys=True))


def default_finger() -> Finger:
    """The default POE finger (110 mm, about 2,500 surface vertices)."""
    return finger_from_config(FingerConfig())
