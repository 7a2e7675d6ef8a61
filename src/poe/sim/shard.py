"""Simulation of one shard (a few trajectories): the unit of work of the process pool or Ray.

A shard depends only on the config and its index, so the same config and seed give the same
samples whatever the number of workers, and a finished shard can be cached and reused.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import math
import time

import numpy as np

from ..config import config_from_dict
from .acoustics import AcousticModel
from .arm import ArmRunner
from .camera import VirtualCamera
from .config import SimConfig
from .streams import ACOUSTIC_STREAMS, background_streams, trajectory_streams
from .randomize import trajectory_config
from .trajectories import plan_trajectory
from .twin import FingerTwin

logger = logging.getLogger(__name__)

__all__ = ["shard_layout", "simulate_shard", "background_recording", "trajectory_lengths", "record_stored",
           "single_threaded"]

_TRAJECTORY_GAP = 5.0  # s between trajectories in the timestamps


def trajectory_lengths(cfg: SimConfig) -> list[int]:
    """Samples per trajectory (the last one may be shorter)."""
    spt = cfg.trajectory.samples_per_trajectory
    n_traj = math.ceil(cfg.n_samples / spt)
    return [min(spt, cfg.n_samples - i * spt) for i in range(n_traj)]


def shard_layout(cfg: SimConfig) -> list[list[int]]:
    """Trajectory ids of each shard."""
    n_traj = len(trajectory_lengths(cfg))
    k = cfg.trajectories_per_shard
    return [list(range(s, min(s + k, n_traj))) for s in range(0, n_traj, k)]


def single_threaded():
    """A context in which BLAS / OpenMP pools use one thread (``threadpoolctl``), whatever the process.

    A shard then computes the same floating-point operations in the same order in-process, in a
    spawned pool worker and in a Ray task, whatever ``OMP_NUM_THREADS`` says: the twin's arrays do
    not depend on the number of workers, the backend or the thread settings (tested). Without
    threadpoolctl installed only the process pool's environment variables pin the threads.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl comes with scipy's usual installs
        logger.warning("threadpoolctl is not installed: BLAS threads are not pinned inside twin shards")
        return contextlib.nullcontext()
    return threadpool_limits(limits=1)


@functools.lru_cache(maxsize=2)
def _models(cfg_json: str):
    cfg = config_from_dict(SimConfig, json.loads(cfg_json))
    twin = FingerTwin(cfg)
    acoustic = AcousticModel(twin.finger, cfg.acoustics, seed=cfg.seed)
    camera = VirtualCamera(cfg.camera, twin.finger.faces)
    return cfg, twin, acoustic, camera


def background_recording(cfg_json: str) -> tuple[np.ndarray, np.ndarray]:
    """The start-up recording (n_mics, n_bg) at the centre pose and its loopback reference (1, n_bg),
    both in the configured raw dtype.

    The finger is at its centre-pose equilibrium (the tendons' pretension, if any, acting).
    """
    with single_threaded():
        return _background(cfg_json)


def _background(cfg_json: str) -> tuple[np.ndarray, np.ndarray]:
    cfg, twin, acoustic, _ = _models(cfg_json)
    rs = background_streams(cfg.seed)
    twin.reset()
    state = twin.step(np.full(2, float(cfg.servo.center_tick)), rs["encoder"])
    twin.reset()
    y, ref = acoustic.record(state.surface, cfg.acoustics.n_background, {k: rs[k] for k in ACOUSTIC_STREAMS},
                             temperature=cfg.acoustics.temperature, reference=True)
    return acoustic.to_dtype(y), acoustic.to_dtype(ref)


def record_stored(acoustic: AcousticModel, n_clip: int, rngs: dict, temperature: float, mesh_vertices: np.ndarray,
                  contact: bool, contact_point: np.ndarray, contact_depth: float, tendon_tension: np.ndarray):
    """Raw audio (m, n_clip) and loopback (1, n_clip) of one sample from its *stored* quantities.

    The acoustics read the state as the file stores it (float32 mesh, contact point and depth,
    tendon tensions), so a file's audio can be re-synthesised from the file alone
    (:func:`poe.sim.resynthesize.resynthesize`) and equals a full simulation bit for bit.
    """
    f64 = np.float64
    load = float(np.asarray(tendon_tension, np.float32).astype(f64).sum())
    y, ref = acoustic.record(np.asarray(mesh_vertices, np.float32).astype(f64), n_clip, rngs, temperature=temperature,
                             contact_point=np.asarray(contact_point, np.float32).astype(f64) if contact else None,
                             contact_depth=float(np.float32(contact_depth)) if contact else 0.0,
                             servo_load=load, reference=True)
    return acoustic.to_dtype(y), acoustic.to_dtype(ref)


_KEYS = ("audio", "reference", "tendon_tension", "servo_positions", "keypoints", "keypoint_visible", "cloud", "timestamp", "trajectory", "contact",
         "contact_point", "contact_depth", "contact_force", "penetration", "mesh_vertices", "iterations",
         "converged", "seconds")


def _solve_step(twin: FingerTwin, arm: ArmRunner, step, rng: np.random.Generator):
    """State, first-touch point (or None) and travel past it of one planned sample."""
    if step.episode is None:
        arm.reset()
        return twin.step(step.goal_ticks, rng), None, 0.0
    if step.new_contact and not arm.begin(step.episode):
        arm.reset()
    if arm.episode is None:  # the arm missed the finger: a plain hold
        return twin.step(step.goal_ticks, rng), None, 0.0
    state, reached = arm.step(step, rng)
    return state, arm.contact_point, reached


def simulate_shard(cfg_json: str, shard_index: int) -> dict[str, np.ndarray]:
    """Simulate the trajectories of shard ``shard_index``; returns per-sample arrays.

    Returns
    -------
    dict with ``audio`` (k, m, n_clip), ``reference`` (k, 1, n_clip), ``tendon_tension`` (k, t) float32, ``servo_positions`` (k, 2), ``keypoints`` (k, 7, 3),
    ``keypoint_visible`` (k, 7), ``cloud_points`` (sum p, 3), ``cloud_offsets`` (k + 1,),
    ``timestamp``, ``trajectory``, ``contact``, ``contact_point`` (k, 3), ``contact_depth``,
    ``contact_force`` (k,) N, ``penetration`` (k,) mm, ``mesh_vertices`` (k, n, 3) float32,
    ``iterations``, ``converged``, ``seconds``.
    """
    with single_threaded():
        return _simulate_shard(cfg_json, shard_index)


def _simulate_shard(cfg_json: str, shard_index: int) -> dict[str, np.ndarray]:
    cfg, twin, acoustic, camera = _models(cfg_json)
    arm = ArmRunner(twin)
    lengths = trajectory_lengths(cfg)
    traj_ids = shard_layout(cfg)[shard_index]
    finger = twin.finger
    kp_ids = np.asarray(finger.keypoint_ids)
    out: dict[str, list] = {k: [] for k in _KEYS}
    spt = cfg.trajectory.samples_per_trajectory
    for tid in traj_ids:
        if cfg.randomize:  # domain randomisation: this trajectory's own mechanics (poe.sim.randomize)
            twin = FingerTwin(trajectory_config(cfg, tid))
            arm = ArmRunner(twin)
        rs = trajectory_streams(cfg.seed, tid)   # one stream per subsystem (poe.sim.streams)
        audio_rngs = {k: rs[k] for k in ACOUSTIC_STREAMS}
        twin.reset()
        arm.reset()
        steps = plan_trajectory(cfg, lengths[tid], rs["trajectory"], episode_rng=rs["arm"])
        temperature = cfg.acoustics.temperature + cfg.acoustics.nuisance_scale * rs["temperature"].normal(0.0, 0.5)
        t0 = tid * (spt * cfg.trajectory.dt + _TRAJECTORY_GAP)
        for step in steps:
            tic = time.perf_counter()
            state, cp, reached = _solve_step(twin, arm, step, rs["encoder"])
            touching = state.contact_force > 0
            temperature += cfg.acoustics.nuisance("temperature_drift") * rs["temperature"].standard_normal()
            mesh32 = state.surface.astype(np.float32)
            y, ref = record_stored(acoustic, cfg.acoustics.n_clip, audio_rngs, temperature, mesh32, touching,
                                   cp if touching else np.full(3, np.nan), reached if touching else 0.0, state.tensions)
            cloud, kp, vis = camera.observe(state.surface, kp_ids, rs["camera"], probe=state.probe)
            out["audio"].append(y)
            out["reference"].append(ref)
            out["tendon_tension"].append(state.tensions.astype(np.float32))
            out["servo_positions"].append(state.servo_positions)
            out["keypoints"].append(kp)
            out["keypoint_visible"].append(vis)
            out["cloud"].append(cloud)
            out["timestamp"].append(t0 + step.time)
            out["trajectory"].append(tid)
            out["contact"].append(touching)
            out["contact_point"].append(cp if touching else np.full(3, np.nan))
            out["contact_depth"].append(reached if touching else 0.0)
            out["contact_force"].append(state.contact_force)
            out["penetration"].append(state.penetration)
            out["mesh_vertices"].append(mesh32)
            out["iterations"].append(state.result.iterations)
            out["converged"].append(state.result.converged)
            out["seconds"].append(time.perf_counter() - tic)
    clouds = out.pop("cloud")
    arrays = {k: np.asarray(v) for k, v in out.items()}
    arrays["cloud_points"] = np.concatenate(clouds).astype(np.float32)
    arrays["cloud_offsets"] = np.concatenate([[0], np.cumsum([len(c) for c in clouds])]).astype(np.int64)
    return arrays
