"""Shared test meshes for poe.arap (trimesh primitives)."""

from __future__ import annotations

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")


def _arrays(mesh):
    return np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)


@pytest.fixture(scope="session")
def icosphere():
    """Closed icosphere, 642 vertices, all triangles acute (cotangent weights > 0)."""
    return _arrays(trimesh.creation.icosphere(subdivisions=3, radius=1.0))


@pytest.fixture(scope="session")
def capsule():
    """Closed capsule (height 2, radius 0.5), subdivided once."""
    m = trimesh.creation.capsule(height=2.0, radius=0.5, count=[12, 12])
    v, f = trimesh.remesh.subdivide(m.vertices, m.faces)
    m = trimesh.Trimesh(v, f, process=True)
    return _arrays(m)


@pytest.fixture(scope="session")
def open_cylinder():
    """Open tube (no caps): boundary edges and some obtuse angles (clamped weights)."""
    m = trimesh.creation.cylinder(radius=0.5, height=2.0, sections=16)
    v, f = trimesh.remesh.subdivide(m.vertices, m.faces)
    m = trimesh.Trimesh(v, f, process=True)
    keep = np.abs(m.face_normals[:, 2]) < 0.5  # drop the caps
    m = trimesh.Trimesh(m.vertices, m.faces[keep], process=False)
    m.remove_unreferenced_vertices()
    return _arrays(m)


def bend_handles(V, frac=0.15, shift=(0.3, 0.0, 0.1)):
    """Fix the lowest ``frac`` of vertices (along z), move the highest ``frac`` by ``shift``."""
    z = V[:, 2]
    lo, hi = np.quantile(z, [frac, 1 - frac])
    base = np.flatnonzero(z <= lo)
    tip = np.flatnonzero(z >= hi)
    ids = np.concatenate([base, tip])
    targets = V[ids].copy()
    targets[len(base):] += np.asarray(shift)
    return ids, targets


@pytest.fixture(scope="session")
def bend():
    return bend_handles


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


@pytest.fixture(scope="session")
def rotation():
    return random_rotation
