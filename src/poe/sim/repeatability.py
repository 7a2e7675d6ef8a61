"""The repeatability protocol in the twin: N clips at each of M fixed poses, torque off, room silence.

What a lab records once for the noise model (docs/calibration.md, "Repeatability protocol"):

- ``holding``: the servos drive to each of ``n_poses`` fixed poses (from rest, fresh play) and hold;
  ``n_clips`` clips there (the servo whine sounds, from the held tendon load);
- ``torque_off``: torque off, the finger back at its centre-pose rest shape, no whine: ``n_clips`` clips;
- ``silence``: speaker off, room and microphones only: ``n_clips`` clips.

Each clip draws its own excitation and noises. The file is format v1; ``trajectory`` is the pose
index (``n_poses`` for torque off, ``n_poses + 1`` for silence) and the attribute ``protocol``
holds ``{"kind": "repeatability", "condition": [...], "n_poses": M, "n_clips": N}``.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from ..config import config_to_dict
from ..data import DatasetWriter, Sample
from ..data.layout import REPEATABILITY_CONDITIONS, repeatability_conditions
from .config import SimConfig
from .shard import _models, background_recording, single_threaded
from .streams import ACOUSTIC_STREAMS

logger = logging.getLogger(__name__)

__all__ = ["simulate_repeatability", "CONDITIONS"]

CONDITIONS = REPEATABILITY_CONDITIONS


def _poses(cfg: SimConfig, n_poses: int) -> np.ndarray:
    """(M, 2) goal ticks, uniform within 60 % of the servos' range (own seed stream)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 3, 0]))
    span = 0.6 * cfg.servo.max_angle_deg / 360.0 * cfg.servo.ticks_per_rev
    return np.round(cfg.servo.center_tick + rng.uniform(-span, span, (n_poses, 2)))


def _clips(cfg, twin, acoustic, camera, state, condition: str, group: int, n_clips: int, t0: float):
    """``n_clips`` samples of one held state under ``condition``."""
    entropy = [int(cfg.seed), 3, 1 + group]
    rngs = {k: np.random.default_rng(np.random.SeedSequence([*entropy, j])) for j, k in enumerate(ACOUSTIC_STREAMS)}
    cam_rng = np.random.default_rng(np.random.SeedSequence([*entropy, 99]))
    load = float(np.sum(state.tensions)) if condition == "holding" else 0.0
    finger = twin.finger
    for c in range(n_clips):
        y, ref = acoustic.record(state.surface, cfg.acoustics.n_clip, rngs, temperature=cfg.acoustics.temperature,
                                 servo_load=load, reference=True, speaker=condition != "silence")
        cloud, kp, vis = camera.observe(state.surface, np.asarray(finger.keypoint_ids), cam_rng)
        yield Sample(audio=acoustic.to_dtype(y), reference=acoustic.to_dtype(ref),
                     tendon_tension=state.tensions.astype(np.float32), servo_positions=state.servo_positions,
                     keypoints=kp, keypoint_visible=vis, cloud=cloud, timestamp=t0 + c * cfg.trajectory.dt,
                     trajectory=group, contact=False, contact_point=None, contact_depth=0.0, contact_force=0.0,
                     mesh_vertices=state.surface.astype(np.float32))


def simulate_repeatability(config: SimConfig, out_path, n_poses: int = 5, n_clips: int = 10,
                           overwrite: bool = False) -> Path:
    """Write the twin's repeatability recording of ``config`` to ``out_path`` (format v1); returns it."""
    if not isinstance(config, SimConfig):
        raise TypeError(f"config: expected a SimConfig, got {type(config).__name__}")
    if int(n_poses) < 2 or int(n_clips) < 2:
        raise ValueError(f"n_poses and n_clips: expected >= 2 each, got {n_poses}, {n_clips}")
    cfg_json = json.dumps(config_to_dict(config), sort_keys=True)
    background, background_ref = background_recording(cfg_json)
    conditions = repeatability_conditions(n_poses, n_clips)
    attrs = {"config": config_to_dict(config), "generator": "poe.sim.repeatability",
             "protocol": {"kind": "repeatability", "condition": conditions, "n_poses": int(n_poses),
                          "n_clips": int(n_clips)}}
    with single_threaded():
        cfg, twin, acoustic, camera = _models(cfg_json)
        writer = DatasetWriter(out_path, finger=twin.finger, sr=cfg.acoustics.sr, background=background,
                               background_reference=background_ref, source="sim", attrs=attrs, overwrite=overwrite,
                               split_seed=cfg.seed)
        try:
            rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), 3, 999]))
            t0 = 0.0
            for group, goal in enumerate(list(_poses(cfg, n_poses)) + [None, None]):
                twin.reset()
                state = twin.step(np.full(2, float(cfg.servo.center_tick)) if goal is None else goal, rng)
                condition = "holding" if goal is not None else CONDITIONS[group - n_poses + 1]
                for sample in _clips(cfg, twin, acoustic, camera, state, condition, group, n_clips, t0):
                    writer.append(sample)
                t0 += n_clips * cfg.trajectory.dt + 5.0
        finally:
            writer.close()
    logger.info("wrote the repeatability recording %s (%d poses x %d clips, torque off, silence)", out_path,
                n_poses, n_clips)
    return Path(out_path)
