"""Watertight surface-of-revolution mesh of the finger with evenly spaced vertices."""

from __future__ import annotations

import numpy as np

from .config import FingerConfig
from .profile import meridian_pieces

__all__ = ["resample_polyline", "revolve_meridian", "surface_mesh", "envelope_mesh"]


def resample_polyline(points: np.ndarray, spacing: float) -> np.ndarray:
    """Resample a polyline uniformly by arc length, keeping both end points.

    Parameters
    ----------
    points : (k, 2) float
    spacing : float
        Target spacing; the actual one is ``length / ceil(length / spacing)``.

    Returns
    -------
    (m, 2) float
    """
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(1, int(np.ceil(s[-1] / spacing - 1e-9)))
    t = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], axis=1)


def _stitch(a: np.ndarray, ta: np.ndarray, b: np.ndarray, tb: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangulate the band between ring ``a`` and ring ``b``.

    ``a``/``b`` hold vertex ids, ``ta``/``tb`` their angular parameters in [0, 1), increasing.
    A ring of one vertex is a pole and gets a fan.
    """
    na, nb = len(a), len(b)
    tris = []
    i = j = 0
    while i < na or j < nb:
        next_a = ta[(i + 1) % na] + (i + 1) // na if na > 1 else np.inf
        next_b = tb[(j + 1) % nb] + (j + 1) // nb if nb > 1 else np.inf
        advance_a = (j >= nb) or (i < na and next_a < next_b)
        if nb == 1:
            advance_a = True
        if na == 1:
            advance_a = False
        if advance_a:
            if i >= na:
                break
            tris.append((a[i % na], a[(i + 1) % na], b[j % nb]))
            i += 1
        else:
            if j >= nb:
                break
            tris.append((a[i % na], b[(j + 1) % nb], b[j % nb]))
            j += 1
    return tris


def revolve_meridian(meridian: np.ndarray, spacing: float, parity: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Revolve a pole-to-pole meridian about +z into a closed triangle mesh.

    Parameters
    ----------
    meridian : (k, 2) float
        (r, z) samples; the first and last have r = 0 (poles).
    spacing : float
        Target distance between neighbouring vertices along each ring.
    parity : int
        Ring ``k`` is rotated by half a step when ``k + parity`` is odd.

    Returns
    -------
    vertices : (n, 3) float
    faces : (m, 3) int64, oriented outward.
    """
    vertices: list[np.ndarray] = []
    rings: list[tuple[np.ndarray, np.ndarray]] = []
    count = 0
    for k, (r, z) in enumerate(meridian):
        if r < 1e-9:
            n = 1
        else:
            n = max(3, int(round(2 * np.pi * r / spacing)))
        offset = 0.5 * ((k + parity) % 2)
        t = (np.arange(n) + offset) / n if n > 1 else np.zeros(1)
        theta = 2 * np.pi * t
        ring_r = 0.0 if n == 1 else r
        vertices.append(np.stack([ring_r * np.cos(theta), ring_r * np.sin(theta), np.full(n, z)], axis=1))
        rings.append((np.arange(count, count + n), t))
        count += n
    faces = []
    for (a, ta), (b, tb) in zip(rings[:-1], rings[1:]):
        faces.extend(_stitch(a, ta, b, tb))
    V = np.concatenate(vertices)
    F = np.asarray(faces, dtype=np.int64)
    # Orient outward: the enclosed signed volume must be positive.
    e1, e2, e3 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    if np.einsum("ij,ij->i", e1, np.cross(e2, e3)).sum() < 0:
        F = F[:, ::-1].copy()
    return V, F


def _meridian(cfg: FingerConfig, envelope: bool) -> tuple[np.ndarray, int]:
    """Resampled pole-to-pole meridian and the index of the base outer edge in it."""
    pieces = meridian_pieces(cfg)
    if envelope:  # a base disk from the axis to the outer edge replaces cavity + annulus
        pieces = [np.stack([np.linspace(0.0, cfg.base_radius, 64), np.zeros(64)], axis=1), *pieces[2:]]
        inner = 1
    else:
        inner = 2
    merid = [resample_polyline(p, cfg.edge_length * np.sqrt(3) / 2) for p in pieces]
    corner = sum(len(m) for m in merid[:inner]) - inner
    merid = np.concatenate([merid[0]] + [m[1:] for m in merid[1:]])
    merid[0, 0] = 0.0
    merid[-1, 0] = 0.0
    return merid, corner


def surface_mesh(cfg: FingerConfig) -> tuple[np.ndarray, np.ndarray]:
    """The rest surface mesh of the finger: cavity wall, base annulus, outer wall and tip.

    Returns
    -------
    vertices : (n, 3) float64, mm, base plane at z = 0
    faces : (m, 3) int64, outward oriented, watertight
    """
    merid, _ = _meridian(cfg, envelope=False)
    return revolve_meridian(merid, cfg.edge_length)


def envelope_mesh(cfg: FingerConfig) -> tuple[np.ndarray, np.ndarray]:
    """The finger's outer envelope: outer wall and tip closed by a base disk (no cavity).

    Its outer-wall and tip vertices coincide exactly with those of :func:`surface_mesh`.

    Returns
    -------
    vertices : (n, 3) float64, mm
    faces : (m, 3) int64, outward oriented, watertight
    """
    _, full_corner = _meridian(cfg, envelope=False)
    merid, corner = _meridian(cfg, envelope=True)
    return revolve_meridian(merid, cfg.edge_length, parity=(full_corner - corner) % 2)
