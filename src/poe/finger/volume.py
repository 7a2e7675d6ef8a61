"""Tetrahedral volume mesh of the finger (for the FEM twin), meshed with gmsh and cached on disk.

The solid is the finger's closed meridian (cavity, base annulus, outer wall and tip) revolved
about +z.  Meshing runs single-threaded with fixed options, so the same config and edge length
give the same mesh; the result is cached as ``.npz`` under ``$POE_CACHE_DIR`` (default
``~/.cache/poe``), keyed by :func:`poe.config.config_hash` of the finger config and the edge length.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from .._optional import require_package
from ..config import config_hash
from .config import FingerConfig
from .profile import meridian_pieces
from .surface import resample_polyline

logger = logging.getLogger(__name__)

__all__ = ["volume_mesh", "mesh_revolved", "cache_dir", "orient_tets", "tet_volumes"]

_MESH_VERSION = 1


def cache_dir() -> Path:
    """The on-disk cache folder (``$POE_CACHE_DIR`` or ``~/.cache/poe``)."""
    root = os.environ.get("POE_CACHE_DIR")
    return Path(root) if root else Path.home() / ".cache" / "poe"


def tet_volumes(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volumes of tetrahedra.

    Parameters
    ----------
    nodes : (p, 3) float
    tets : (q, 4) int

    Returns
    -------
    (q,) float64, positive for positively oriented tets.
    """
    a, b, c, d = (nodes[tets[:, i]] for i in range(4))
    return np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a)) / 6.0


def orient_tets(nodes: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Return a copy of ``tets`` (q, 4) with every tet positively oriented (swap two vertices)."""
    tets = np.array(tets, dtype=np.int64, copy=True)
    neg = tet_volumes(nodes, tets) < 0
    tets[neg, 0], tets[neg, 1] = tets[neg, 1].copy(), tets[neg, 0].copy()
    return tets


def _meridian_polygon(cfg: FingerConfig, spacing: float) -> np.ndarray:
    """The closed meridian as one (k, 2) (r, z) polyline from apex pole to tip pole."""
    pieces = [resample_polyline(p, spacing) for p in meridian_pieces(cfg)]
    merid = np.concatenate([pieces[0]] + [p[1:] for p in pieces[1:]])
    merid[0, 0] = 0.0
    merid[-1, 0] = 0.0
    return merid


def mesh_revolved(meridian: np.ndarray, edge_length: float) -> tuple[np.ndarray, np.ndarray]:
    """Tet-mesh the solid of revolution about +z of a closed meridian, with gmsh.

    Parameters
    ----------
    meridian : (k, 2) float
        (r, z) polyline from a point on the axis (r = 0) to another point on the axis; the
        segment along the axis closes it. Corners (turns above ~18 degrees) are kept sharp.
    edge_length : float
        Target tet edge length.

    Returns
    -------
    nodes : (p, 3) float64
    tets : (q, 4) int64, positively oriented.
    """
    merid = np.asarray(meridian, dtype=np.float64)
    if merid.ndim != 2 or merid.shape[1] != 2 or len(merid) < 3:
        raise ValueError(f"meridian: expected shape (k, 2) with k >= 3, got {merid.shape}")
    if abs(merid[0, 0]) > 1e-12 or abs(merid[-1, 0]) > 1e-12:
        raise ValueError("meridian: the first and last points must lie on the axis (r = 0)")
    gmsh = require_package("gmsh", extra="sim", purpose="meshing the finger volume")
    initialized_here = not gmsh.isInitialized()
    if initialized_here:
        gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.NumThreads", 1)
        gmsh.option.setNumber("Mesh.RandomSeed", 1)
        gmsh.model.add("poe_finger_volume")
        occ = gmsh.model.occ
        # The meridian in the x-z plane (x = r), closed along the axis between the two poles.
        pts = [occ.addPoint(float(r), 0.0, float(z)) for r, z in merid]
        curves = []
        corner_idx = _corners(merid)
        for a, b in zip(corner_idx[:-1], corner_idx[1:]):
            if b - a == 1:
                curves.append(occ.addLine(pts[a], pts[b]))
            else:
                curves.append(occ.addSpline(pts[a:b + 1]))
        curves.append(occ.addLine(pts[-1], pts[0]))  # along the axis
        loop = occ.addCurveLoop(curves)
        surf = occ.addPlaneSurface([loop])
        occ.revolve([(2, surf)], 0, 0, 0, 0, 0, 1, 2 * np.pi)
        occ.synchronize()
        gmsh.option.setNumber("Mesh.MeshSizeMax", float(edge_length))
        gmsh.option.setNumber("Mesh.MeshSizeMin", float(edge_length) * 0.5)
        gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
        gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 1)
        gmsh.option.setNumber("Mesh.Algorithm3D", 1)
        gmsh.option.setNumber("Mesh.Optimize", 1)
        for attempt, algorithm in enumerate((6, 5, 1)):  # Frontal-Delaunay, Delaunay, MeshAdapt
            gmsh.option.setNumber("Mesh.Algorithm", algorithm)
            try:
                gmsh.model.mesh.clear()
                gmsh.model.mesh.generate(3)
                break
            except Exception as exc:  # gmsh raises a bare Exception on invalid boundary meshes
                if attempt == 2:
                    raise RuntimeError(f"gmsh could not mesh the volume at edge length {edge_length}: {exc}") from exc
                logger.debug("gmsh 2-D algorithm %d failed (%s); retrying", algorithm, exc)
        tags, coords, _ = gmsh.model.mesh.getNodes()
        etypes, _, enodes = gmsh.model.mesh.getElements(3)
        if 4 not in list(etypes):
            raise RuntimeError("gmsh produced no linear tetrahedra for the finger volume")
        tet_nodes = np.asarray(enodes[list(etypes).index(4)], dtype=np.int64).reshape(-1, 4)
    finally:
        gmsh.model.remove()
        if initialized_here:
            gmsh.finalize()
    nodes, tets = _compact(np.asarray(coords, dtype=np.float64).reshape(-1, 3), np.asarray(tags, dtype=np.int64),
                           tet_nodes)
    return nodes, orient_tets(nodes, tets)


def _corners(merid: np.ndarray) -> list[int]:
    """Indices where the meridian (k, 2) turns by more than ~18 degrees, plus both ends: the smooth
    pieces between them become splines, so the corners stay sharp."""
    corner_idx = [0]
    for i in range(1, len(merid) - 1):
        v1 = merid[i] - merid[i - 1]
        v2 = merid[i + 1] - merid[i]
        cosang = np.dot(v1, v2) / (np.linalg.norm(v1) * np.linalg.norm(v2) + 1e-12)
        if cosang < 0.95:
            corner_idx.append(i)
    corner_idx.append(len(merid) - 1)
    return corner_idx


def _compact(coords: np.ndarray, tags: np.ndarray, tet_nodes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep only the nodes used by tets, renumbered compactly in gmsh tag order."""
    used = np.unique(tet_nodes)
    lookup = np.full(tags.max() + 1, -1, dtype=np.int64)
    lookup[tags] = np.arange(len(tags))
    nodes = coords[lookup[used]]
    remap = np.full(tags.max() + 1, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    nodes[np.abs(nodes) < 1e-12] = 0.0
    return nodes, remap[tet_nodes]


def volume_mesh(cfg: FingerConfig | None = None, edge_length: float = 6.0) -> tuple[np.ndarray, np.ndarray]:
    """Tetrahedral mesh of the finger volume (silicone between cavity and outer wall).

    Parameters
    ----------
    cfg : FingerConfig, optional
        Finger geometry (default geometry if None).
    edge_length : float
        Target tet edge length in mm (6 mm gives a coarse mesh of several hundred nodes,
        like the authors' SOFA scene).

    Returns
    -------
    nodes : (p, 3) float64
        Node positions in mm (base frame).
    tets : (q, 4) int64
        Positively oriented tetrahedra (``tet_volumes(nodes, tets) > 0``).
    """
    cfg = FingerConfig() if cfg is None else cfg
    if not edge_length > 0:
        raise ValueError(f"edge_length must be > 0, got {edge_length}")
    key = f"finger_volume_v{_MESH_VERSION}_{config_hash(cfg)}_{float(edge_length):.4g}.npz"
    path = cache_dir() / key
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as data:
                nodes, tets = data["nodes"], data["tets"]
            return nodes.astype(np.float64), tets.astype(np.int64)
        except (OSError, KeyError, ValueError):
            logger.warning("ignoring unreadable volume-mesh cache %s", path)
    merid = _meridian_polygon(cfg, spacing=min(1.0, edge_length / 3))
    nodes, tets = mesh_revolved(merid, float(edge_length))
    vol = tet_volumes(nodes, tets)
    if np.any(vol <= 0):
        raise RuntimeError(f"gmsh produced {int((vol <= 0).sum())} degenerate tetrahedra")
    logger.info("meshed finger volume: %d nodes, %d tets (edge %.3g mm)", len(nodes), len(tets), edge_length)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, nodes=nodes, tets=tets)
        os.replace(tmp, path)
    except OSError as exc:  # a read-only home is not fatal
        logger.warning("could not cache the volume mesh at %s: %s", path, exc)
    return nodes, tets
