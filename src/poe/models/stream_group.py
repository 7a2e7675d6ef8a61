"""The next frame of several :class:`~poe.models.proprioceptor.ShapeStream` at once (a gripper's
fingers): the warm-started POE-M frames of streams on one mesh solved together by
:func:`poe.arap.solve_streams` (the same bits as one stream at a time, less CPU; docs/gripper.md,
"Timings")."""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from ..arap import solve_streams

__all__ = ["shapes_from_keypoints"]


def shapes_from_keypoints(streams: Sequence, keypoints: Sequence) -> list[np.ndarray]:
    """``[s.shape_from_keypoints(k) for s, k in zip(streams, keypoints)]``, the same meshes and the
    same stream states, with the warm-started frames of streams that share one mesh setup (their
    solvers forked from one :class:`poe.arap.SmoothedARAP`) and the same iterations, tolerance and
    extrapolation solved in lockstep. Each such stream's ``cpu_s["arap"]`` gets an equal share of
    the lockstep's CPU time.

    Parameters
    ----------
    streams : sequence of ShapeStream
    keypoints : sequence of (7, 3) float
        One set of key points (mm) per stream.

    Returns
    -------
    list of (n, 3) float64
        One mesh per stream.
    """
    if len(keypoints) != len(streams):
        raise ValueError(f"keypoints: expected {len(streams)} key-point sets (one per stream), got {len(keypoints)}")
    groups: dict[tuple, list[int]] = {}
    for i, s in enumerate(streams):
        if s.warm:
            key = (id(s.solver.operators), s.warm_iters, s.proprioceptor.model.mesher.tol, s.extrapolation)
            groups.setdefault(key, []).append(i)
    out: list[np.ndarray | None] = [None] * len(streams)
    for (_, iters, tol, extrapolation), members in groups.items():
        if len(members) < 2:
            continue
        c0 = time.thread_time()
        handles = []
        for i in members:
            s = streams[i]
            s.frames += 1
            handles.append(s.proprioceptor.model.mesher.handle_positions(np.asarray(keypoints[i], dtype=np.float64)))
        results = solve_streams([streams[i].solver for i in members], handles, max_iters=iters, tol=tol,
                                extrapolation=extrapolation)
        share = (time.thread_time() - c0) / len(members)
        for i, r in zip(members, results):
            out[i] = streams[i].accept(r.vertices, share)
    for i, s in enumerate(streams):
        if out[i] is None:
            out[i] = s.shape_from_keypoints(keypoints[i])
    return out
