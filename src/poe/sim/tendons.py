"""Tendons as frictionless constant-tension cables through embedded channel points.

A cable's potential is ``T * l(x)``, where ``l`` is the deformed length of the polyline of
channel points (each a fixed linear combination of FEM nodes).  Its gradient pulls the channel
straight and shortens it: the distributed load a real tendon in a channel exerts.  The anchor
(the last point) is spread over the nodes in a small ball so the elements there do not invert.
The cable is driven to a target *displacement* ``l0 - l(x)`` by solving for ``T`` together with
the displacement field (see :mod:`poe.sim.equilibrium`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .embedding import embed_points, smooth_weights

__all__ = ["Cable", "block_diagonal", "tendon_preload"]


def block_diagonal(blocks: np.ndarray) -> sp.csr_matrix:
    """Sparse block-diagonal matrix of ``blocks`` (k, 3, 3)."""
    k = len(blocks)
    rows = np.repeat(np.arange(3 * k).reshape(k, 3), 3, axis=1).ravel()
    cols = np.tile(np.arange(3 * k).reshape(k, 3), (1, 3)).ravel()
    return sp.csr_matrix((blocks.ravel(), (rows, cols)), shape=(3 * k, 3 * k))


class Cable:
    """One tendon: a polyline of channel points embedded in the tet mesh.

    Parameters
    ----------
    nodes : (p, 3) float
        Rest FEM nodes.
    tets : (q, 4) int
    path : (k, 3) float
        Channel centre line from the base (first point) to the anchor (last point).
    anchor_radius : float
        Radius (mm) of the ball of nodes that shares the anchor load.
    """

    def __init__(self, nodes: np.ndarray, tets: np.ndarray, path: np.ndarray, anchor_radius: float = 4.0):
        path = np.asarray(path, dtype=np.float64)
        if path.ndim != 2 or path.shape[1] != 3 or len(path) < 2:
            raise ValueError(f"path: expected shape (k, 3) with k >= 2, got {path.shape}")
        W = embed_points(nodes, tets, path).tolil()
        W[len(path) - 1] = smooth_weights(nodes, path[-1], anchor_radius)
        self.W = W.tocsr()
        D = (self.W[1:] - self.W[:-1]).tocsr()
        self._Dk = sp.kron(D, sp.identity(3, format="csr"), format="csr")  # (3 nseg, 3p)
        self._DkT = self._Dk.T.tocsr()
        self.n_nodes = len(nodes)
        self.rest_length = self.length(np.asarray(nodes, dtype=np.float64))
        self.rest_bend = self.bend(np.asarray(nodes, dtype=np.float64))

    def points(self, x: np.ndarray) -> np.ndarray:
        """Deformed channel points (k, 3) for node positions ``x`` (p, 3)."""
        return self.W @ x

    def length(self, x: np.ndarray) -> float:
        """Deformed cable length l(x) in mm."""
        d = (self._Dk @ x.ravel()).reshape(-1, 3)
        return float(np.linalg.norm(d, axis=1).sum())

    def bend(self, x: np.ndarray) -> float:
        """Accumulated turning angle (rad) of the deformed channel polyline: the tendon's wrap."""
        d = (self._Dk @ x.ravel()).reshape(-1, 3)
        e = d / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]
        cos = np.clip(np.einsum("ij,ij->i", e[:-1], e[1:]), -1.0, 1.0)
        return float(np.arccos(cos).sum())

    def displacement(self, x: np.ndarray) -> float:
        """Pulled-in length ``l0 - l(x)`` (mm); positive when the channel shortened."""
        return self.rest_length - self.length(x)

    def gradient(self, x: np.ndarray) -> np.ndarray:
        """dl/dx (3p,)."""
        d = (self._Dk @ x.ravel()).reshape(-1, 3)
        e = d / np.maximum(np.linalg.norm(d, axis=1), 1e-9)[:, None]
        return self._DkT @ e.ravel()

    def gradient_hessian(self, x: np.ndarray) -> tuple[np.ndarray, sp.csr_matrix]:
        """dl/dx (3p,) and d2l/dx2 (3p, 3p) (positive semi-definite)."""
        d = (self._Dk @ x.ravel()).reshape(-1, 3)
        s = np.linalg.norm(d, axis=1)
        s = np.maximum(s, 1e-9)
        e = d / s[:, None]
        grad = self._DkT @ e.ravel()
        M = (np.eye(3)[None] - e[:, :, None] * e[:, None, :]) / s[:, None, None]
        H = self._DkT @ (block_diagonal(M) @ self._Dk)
        return grad, H.tocsr()


def tendon_preload(config) -> np.ndarray:
    """Each tendon's length offset (t,) mm at the centre pose, drawn from the dataset seed.

    Negative: slack that the pulley must take up before the tendon carries load; positive: a
    pretension of ``tendon_stiffness * offset`` N at the centre pose. ``config.servo.tendon_offsets``,
    when given (a calibrated twin), replaces the draw.
    """
    n = config.finger.tendon_count
    if config.servo.tendon_offsets is not None:
        if len(config.servo.tendon_offsets) != n:
            raise ValueError(f"TwinServoConfig.tendon_offsets: expected {n} values (one per tendon), "
                             f"got {len(config.servo.tendon_offsets)}")
        return np.asarray(config.servo.tendon_offsets, dtype=float)
    rng = np.random.default_rng(np.random.SeedSequence([int(config.seed), 7003]))
    return rng.uniform(*config.servo.tendon_preload, n)
