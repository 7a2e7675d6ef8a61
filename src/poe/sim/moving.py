"""Moving-twin streams: a motion (:mod:`poe.sim.motion`), its continuous audio
(:mod:`poe.sim.stream_synthesis`) and camera frames, written as format-v1 stream files.

::

    from poe.sim.moving import StreamSimConfig, simulate_stream
    path = simulate_stream(StreamSimConfig(), index=0, out_path="data/sim/stream0.h5")

Every stream ``index`` of a config draws from its own random streams
(:func:`poe.sim.streams.motion_streams`); the finger, device constants, background recording and
tendon preload are the static twin's for the same ``sim`` config and seed, so a model trained on
static samples of ``sim`` meets the same device in the streams.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import config_to_dict
from ..data.stream import StreamData, write_stream
from .config import SimConfig
from .motion import MotionConfig, MotionTrack, simulate_motion
from .motion_contact import StreamContactConfig, contact_at
from .shard import _models, background_recording, single_threaded
from .source import made_by_this_code, twin_source_hash
from .stream_synthesis import synthesize_stream
from .streams import ACOUSTIC_STREAMS, motion_streams

logger = logging.getLogger(__name__)

__all__ = ["StreamSimConfig", "simulate_stream", "simulate_streams", "stream_path", "stream_audio", "camera_frames"]


@dataclass
class StreamSimConfig:
    """A set of moving-twin streams: the twin (``sim``, the static twin's config), the motion and
    (opt-in, :mod:`poe.sim.motion_contact`) the arm's contact episodes during holds."""

    sim: SimConfig = field(default_factory=SimConfig)
    motion: MotionConfig = field(default_factory=MotionConfig)
    contact: StreamContactConfig = field(default_factory=StreamContactConfig)


def _identity(config: StreamSimConfig) -> dict:
    """The config as it names and labels its streams: without the ``contact`` section while contact
    is off, so streams without contact keep the names and attributes they had before it existed."""
    d = config_to_dict(config)
    if not config.contact.enabled:
        d.pop("contact", None)
    return d


def stream_audio(acoustic, track: MotionTrack, motion: MotionConfig, rngs: dict, temperature: float,
                 drift_per_frame: float) -> tuple[np.ndarray, np.ndarray]:
    """Raw audio (m, S) and loopback (1, S) of ``track`` in the configured dtype (S = duration x sr)."""
    cfg = acoustic.config
    n = int(round(motion.duration_s * cfg.sr))
    hop = max(1, int(round(motion.audio_hop_s * cfg.sr)))
    contact = None if track.contact is None else (lambda t: contact_at(track, t))
    y, ref = synthesize_stream(acoustic, track.at, track.load_at, n, {k: rngs[k] for k in ACOUSTIC_STREAMS},
                               hop=hop, temperature=temperature, drift_per_frame=drift_per_frame,
                               temperature_rng=rngs["temperature"], contact_at=contact)
    return acoustic.to_dtype(y), acoustic.to_dtype(ref)


def camera_frames(camera, track: MotionTrack, motion: MotionConfig, keypoint_ids, rng) -> dict:
    """Camera frames at ``camera_rate`` over the stream: times, clouds, key points, visibility."""
    times = np.arange(0.0, motion.duration_s + 1e-9, 1.0 / motion.camera_rate)
    clouds, kps, vis = [], [], []
    for t in times:
        V = track.at([t])[0]
        if motion.camera:
            cloud, kp, v = camera.observe(V, keypoint_ids, rng)
        else:   # markers only, exact (no rendering)
            cloud, kp, v = np.zeros((0, 3), np.float32), V[keypoint_ids], np.ones(len(keypoint_ids), bool)
        clouds.append(np.asarray(cloud, np.float32))
        kps.append(kp)
        vis.append(v)
    return {"camera_time": times, "clouds": clouds, "keypoints": np.asarray(kps, np.float32),
            "keypoint_visible": np.asarray(vis, bool)}


def simulate_stream(config: StreamSimConfig, index: int, out_path, *, overwrite: bool = True) -> Path:
    """Simulate moving-twin stream ``index`` of ``config`` and write it to ``out_path`` (format-v1 stream)."""
    if not isinstance(config, StreamSimConfig):
        raise TypeError(f"config: expected a StreamSimConfig, got {type(config).__name__}")
    cfg, motion = config.sim, config.motion
    cfg_json = json.dumps(config_to_dict(cfg), sort_keys=True)
    tic = time.perf_counter()
    with single_threaded():
        _, twin, acoustic, camera = _models(cfg_json)
        rs = motion_streams(cfg.seed, index)
        track = simulate_motion(twin, motion, rs, contact=config.contact)
        t_fem = time.perf_counter() - tic
        ac = cfg.acoustics
        temperature = ac.temperature + ac.nuisance_scale * rs["temperature"].normal(0.0, 0.5)
        drift = ac.nuisance("temperature_drift") * np.sqrt(motion.audio_hop_s / cfg.trajectory.dt)
        audio, ref = stream_audio(acoustic, track, motion, rs, temperature, drift)
        t_audio = time.perf_counter() - tic - t_fem
        cam = camera_frames(camera, track, motion, np.asarray(twin.finger.keypoint_ids), rs["camera"])
        background, background_ref = background_recording(cfg_json)
    data = StreamData(audio=audio, reference=ref, shape_time=track.time, mesh_vertices=track.vertices,
                      tendon_tension=track.tensions, servo_positions=track.servo_positions,
                      servo_time=track.frame_time, goal_ticks=track.goal_ticks, contact=track.contact, **cam)
    attrs = {"stream_config": _identity(config), "stream_index": int(index), "generator": "poe.sim.moving",
             "twin_source": twin_source_hash()}
    path = write_stream(out_path, data, finger=twin.finger, sr=ac.sr, background=background,
                        background_reference=background_ref, attrs=attrs, overwrite=overwrite)
    logger.info("stream %d: %.1f s, FEM %.1f s, audio %.1f s, total %.1f s -> %s", index, motion.duration_s,
                t_fem, t_audio, time.perf_counter() - tic, path)
    return path


def stream_path(config: StreamSimConfig, index: int, root="data/sim/streams") -> Path:
    """``<root>/<sim name>-<config hash>-s<index>.h5``: where :func:`simulate_streams` caches stream ``index``."""
    return Path(root) / f"{config.sim.name}-{_identity_hash(config)}-s{int(index):03d}.h5"


def _identity_hash(config: StreamSimConfig, length: int = 12) -> str:
    """:func:`poe.config.config_hash` of :func:`_identity` (the same hash as before contact existed
    for a config without contact)."""
    import hashlib

    return hashlib.sha256(json.dumps(_identity(config), sort_keys=True, default=str).encode()).hexdigest()[:length]


def simulate_streams(config: StreamSimConfig, indices, root="data/sim/streams", progress: bool = False) -> list[Path]:
    """Streams ``indices`` of ``config`` (simulated, or reused when a valid file of this config exists)."""
    from ..data.stream import StreamFile

    paths = []
    it = list(indices)
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(it, desc="moving-twin streams", unit="stream")
    for i in it:
        p = stream_path(config, i, root)
        try:
            reuse = made_by_this_code(StreamFile(p).attrs.get("twin_source"), p)
        except (OSError, ValueError, KeyError):
            reuse = False
        if not reuse:
            simulate_stream(config, i, p, overwrite=True)
        paths.append(p)
    return paths
