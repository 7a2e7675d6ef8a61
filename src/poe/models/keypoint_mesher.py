"""Key points -> full finger mesh: the one component POE-M, :class:`Proprioceptor` and ``poe-live`` use.

:class:`KeypointMesher` deforms the finger's rest *envelope* (:attr:`poe.finger.Finger.envelope`:
outer wall and tip closed by the base disk) with smoothed ARAP (:class:`poe.arap.SmoothedARAP`),
the used key points and the fixed base vertices as handles. A call is a pure function of its
arguments: the start of the solve is either the rest mesh, the converged mesh of the nearest
*anchor* pose (``start="anchor"``), or a mesh the caller passes (``initial=``, e.g. the previous
frame of a stream, see :class:`poe.models.proprioceptor.ShapeStream`). Nothing is remembered between
calls except the factorisation and the anchor meshes, which depend only on the construction
arguments.
"""

from __future__ import annotations

import logging

import numpy as np

logger = logging.getLogger(__name__)

__all__ = ["KeypointMesher"]

_STARTS = ("anchor", "rest")


class KeypointMesher:
    """Smoothed-ARAP envelope meshes from key-point positions.

    Parameters
    ----------
    finger : poe.finger.Finger
    keypoints_used : (K,) bool, optional
        Key points that are handles (default all); rows of unused key points are ignored.
    lam : float
        Rotation smoothing weight of :class:`poe.arap.SmoothedARAP` (5e-4).
    max_iters : int
        Local-global iterations of a call (unless overridden per call).
    tol : float
        Relative energy change that stops the solver.
    anchors : (a, 3 * used) float, optional
        Anchor key-point poses for ``start="anchor"`` (flattened used key points); their meshes are
        solved once, from the rest mesh, with ``anchor_iters`` iterations, on first use.
    anchor_iters : int

    Attributes
    ----------
    handle_ids : (h,) int64
        Envelope vertex ids of the handles: the used key points, then the base vertices not
        already among them.
    faces : (me, 3) int64
        Triangles of the meshes returned.
    rest_vertices : (ne, 3) float64
    """

    def __init__(self, finger, keypoints_used=None, *, lam: float = 5e-4, max_iters: int = 25, tol: float = 1e-6,
                 anchors=None, anchor_iters: int = 100):
        env = finger.envelope
        self.n_keypoints = int(finger.n_keypoints)
        used = np.ones(self.n_keypoints, bool) if keypoints_used is None else np.asarray(keypoints_used, bool)
        if used.shape != (self.n_keypoints,):
            raise ValueError(f"keypoints_used: expected shape ({self.n_keypoints},), got {used.shape}")
        if not used.any():
            raise ValueError("keypoints_used: at least one key point must be a handle")
        self.keypoints_used = used
        self.rest_vertices = np.asarray(env.vertices, np.float64)
        self.faces = np.asarray(env.faces, np.int64)
        kp = np.asarray(env.keypoint_ids, np.int64)[used]
        base = np.setdiff1d(np.asarray(env.base_ids, np.int64), kp)
        self.handle_ids = np.concatenate([kp, base])
        self._base = self.rest_vertices[base]
        self.lam, self.max_iters, self.tol = float(lam), int(max_iters), float(tol)
        self.anchor_iters = int(anchor_iters)
        self.anchors = None
        if anchors is not None:
            a = np.asarray(anchors, np.float64)
            if a.ndim != 2 or a.shape[1] != 3 * int(used.sum()) or len(a) == 0:
                raise ValueError(f"anchors: expected shape (a, {3 * int(used.sum())}) with a >= 1, got {a.shape}")
            self.anchors = a
        self._solver = None
        self._anchor_meshes = None

    @property
    def solver(self):
        """The factorised :class:`poe.arap.SmoothedARAP` of the rest envelope (built on first use)."""
        if self._solver is None:
            from ..arap import SmoothedARAP

            self._solver = SmoothedARAP(self.rest_vertices, self.faces, self.handle_ids, lam=self.lam)
        return self._solver

    def handle_positions(self, keypoints) -> np.ndarray:
        """(h, 3) handle targets: the used rows of ``keypoints`` (K, 3), then the rest base vertices."""
        kp = np.asarray(keypoints, np.float64)
        if kp.shape != (self.n_keypoints, 3):
            raise ValueError(f"keypoints: expected shape ({self.n_keypoints}, 3), got {kp.shape}")
        kp = kp[self.keypoints_used]
        if not np.all(np.isfinite(kp)):
            raise ValueError("keypoints: the used key points must be finite")
        return np.concatenate([kp, self._base])

    def anchor_meshes(self) -> np.ndarray:
        """(a, ne, 3) converged meshes of the anchor poses (solved once from the rest mesh)."""
        if self.anchors is None:
            raise ValueError("KeypointMesher: no anchors were given; use start='rest'")
        if self._anchor_meshes is None:
            base = np.broadcast_to(self._base, (len(self.anchors),) + self._base.shape)
            handles = np.concatenate([self.anchors.reshape(len(self.anchors), -1, 3), base], axis=1)
            # one batch solve: each anchor as its own solve gives it, to rounding (each stops on its own)
            self._anchor_meshes = self.solver.solve(handles, max_iters=self.anchor_iters, tol=1e-9).vertices
        return self._anchor_meshes

    def nearest_anchor(self, keypoints) -> int:
        """Index of the anchor pose nearest to the used rows of ``keypoints`` (K, 3)."""
        if self.anchors is None:
            raise ValueError("KeypointMesher: no anchors were given; use start='rest'")
        kp = self.handle_positions(keypoints)[: int(self.keypoints_used.sum())].reshape(-1)
        return int(np.argmin(np.linalg.norm(self.anchors - kp, axis=1)))

    def mesh(self, keypoints, *, start: str = "anchor", initial=None, max_iters: int | None = None) -> np.ndarray:
        """The deformed envelope (ne, 3) float64 mm for key points (K, 3) mm.

        Parameters
        ----------
        keypoints : (K, 3) float
        start : {"anchor", "rest"}
            Where the solve starts when ``initial`` is None: the converged mesh of the nearest
            anchor pose (the rest mesh when there are no anchors), or the rest mesh.
        initial : (ne, 3) float, optional
            Start from these vertices instead (a stream's previous frame).
        max_iters : int, optional
            Iterations of this call (default ``self.max_iters``).
        """
        if start not in _STARTS:
            raise ValueError(f"start: expected one of {_STARTS}, got {start!r}")
        handles = self.handle_positions(keypoints)
        iters = self.max_iters if max_iters is None else int(max_iters)
        if initial is None and start == "anchor" and self.anchors is not None:
            initial = self.anchor_meshes()[self.nearest_anchor(keypoints)]
        if initial is not None:
            initial = np.asarray(initial, np.float64)
            if initial.shape != self.rest_vertices.shape:
                raise ValueError(f"initial: expected shape {self.rest_vertices.shape}, got {initial.shape}")
        return self.solver.solve(handles, max_iters=iters, tol=self.tol, initial=initial, warm_start=False).vertices

    def __repr__(self) -> str:
        return (f"KeypointMesher({int(self.keypoints_used.sum())} key points + {len(self._base)} base handles, "
                f"lam={self.lam:g}, max_iters={self.max_iters}, anchors={0 if self.anchors is None else len(self.anchors)})")
