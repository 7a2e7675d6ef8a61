"""``poe-collect --protocol repeatability``: the noise-model recording on the real finger.

What a lab records once (docs/calibration.md, "Repeatability protocol"), the hardware version of
:mod:`poe.sim.repeatability`, in the same order and the same format-v1 layout:

- ``holding``: the servos drive to each of ``n_poses`` fixed poses (seeded, uniform inside the
  servo limits) and hold them; ``n_clips`` clips at each (the servo whine sounds, the speaker plays);
- ``torque_off``: torque switched off (read back from every servo), the finger relaxes to its
  rest shape for ``rest_s``; ``n_clips`` clips without whine;
- ``silence``: torque still off and the speaker silent (:attr:`DuplexAudio.speaker_on`); ``n_clips``
  clips of the room and the microphones.

Every clip also stores the encoders and the camera's cloud and key points (as ``poe-collect``
does), ``trajectory`` is the pose index (``n_poses`` for torque off, ``n_poses + 1`` for silence),
``contact`` is False, and the attribute ``protocol`` =
``{"kind": "repeatability", "condition": [...], "n_poses": M, "n_clips": N, "poses": [...]}`` names
every planned sample's condition, so ``poe-calibrate --repeatability`` reads the file as it reads the
twin's. Each clip is appended and flushed on its own: Ctrl-C, a crash or an unplugged servo keeps the
finished clips and leaves torque off and the speaker back on; the same command resumes (a resume with
another protocol, or with settings that change the data, is refused before anything moves). A file
stopped before its end is not yet a repeatability recording for the reader (its ``condition`` list
is longer than the file): resume it.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..data.layout import REPEATABILITY_CONDITIONS, repeatability_conditions
from .camera import DirectoryCamera
from .collect import (CollectResult, ResumeMismatchError, _check_setup, _config_dict, _MicWatch, _resume_state,
                      _with_retries, check_background, record_background, torque_report_on_error)
from .config import CollectConfig, ServoBusConfig
from .microphones import AudioOverflowError, DuplexAudio
from .pointclouds import CloudProcessor
from .servos import ServoBus

__all__ = ["RepeatabilityProtocol", "plan_poses", "plan_conditions", "collect_repeatability", "CONDITIONS"]

logger = logging.getLogger(__name__)

#: the conditions, in recording order (:data:`poe.data.layout.REPEATABILITY_CONDITIONS`)
CONDITIONS = REPEATABILITY_CONDITIONS


@dataclass
class RepeatabilityProtocol:
    """``n_clips`` clips at each of ``n_poses`` poses (seed ``seed``), torque off and silence.

    ``rest_s``: seconds the finger relaxes after torque off before the first torque-off clip.
    """

    n_poses: int = 5
    n_clips: int = 10
    seed: int = 0
    rest_s: float = 2.0

    def __post_init__(self) -> None:
        for name in ("n_poses", "n_clips", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise TypeError(f"protocol.{name}: expected an integer, got {type(value).__name__} {value!r}")
        if self.n_poses < 2 or self.n_clips < 2:
            raise ValueError(f"protocol: expected n_poses >= 2 and n_clips >= 2, got {self.n_poses}, {self.n_clips}")
        if self.seed < 0:
            raise ValueError(f"protocol.seed: expected >= 0, got {self.seed}")
        if not (isinstance(self.rest_s, (int, float)) and self.rest_s >= 0):
            raise ValueError(f"protocol.rest_s: expected a number >= 0, got {self.rest_s!r}")

    @property
    def n_samples(self) -> int:
        return (self.n_poses + 2) * self.n_clips


def plan_poses(servo: ServoBusConfig, protocol: RepeatabilityProtocol) -> np.ndarray:
    """(n_poses, n_servos) int64 goal pulses, uniform inside ``[min_positions, max_positions]`` (seeded)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(protocol.seed), 3]))
    lo = np.asarray(servo.min_positions, dtype=np.int64)
    hi = np.asarray(servo.max_positions, dtype=np.int64)
    return rng.integers(lo, hi + 1, size=(protocol.n_poses, len(lo))).astype(np.int64)


def plan_conditions(protocol: RepeatabilityProtocol) -> tuple[list[str], np.ndarray]:
    """Each planned sample's condition (list of str) and group (n,) int64: pose, then M (torque off), M + 1."""
    M, N = protocol.n_poses, protocol.n_clips
    conditions = repeatability_conditions(M, N)
    groups = np.concatenate([np.repeat(np.arange(M), N), np.full(N, M), np.full(N, M + 1)]).astype(np.int64)
    return conditions, groups


def _protocol_attr(protocol: RepeatabilityProtocol, poses: np.ndarray) -> dict:
    return {"kind": "repeatability", "condition": plan_conditions(protocol)[0], "n_poses": int(protocol.n_poses),
            "n_clips": int(protocol.n_clips), "poses": poses.tolist(), "seed": int(protocol.seed),
            "rest_s": float(protocol.rest_s)}


def _check_resume_protocol(path: Path, want: dict) -> None:
    from ..data import PoeDataset

    try:
        ds = PoeDataset(path)
    except (OSError, ValueError):
        return
    with ds:
        have = ds.attrs.get("protocol")
    if not isinstance(have, dict) or have.get("kind") != "repeatability":
        raise ResumeMismatchError(f"{path}: cannot resume: not a repeatability recording (no attribute protocol)")
    diff = [f"{k}: file {have.get(k)!r}, protocol {want[k]!r}" for k in ("n_poses", "n_clips", "poses", "seed")
            if have.get(k) != want[k]]
    if diff:
        raise ResumeMismatchError(f"{path}: cannot resume: recorded with another protocol ({'; '.join(diff)})")


class _Recorder:
    """Records one clip (audio, encoders, cloud) per call, in the state the protocol has set."""

    def __init__(self, cfg: CollectConfig, audio, bus, camera, processor, mics: _MicWatch, result: CollectResult,
                 t_offset: float) -> None:
        self.cfg, self.audio, self.bus, self.camera, self.processor = cfg, audio, bus, camera, processor
        self.mics, self.result, self.t_offset, self.t_start = mics, result, t_offset, time.monotonic()
        self.reference = None

    def set_state(self, condition: str, pose, protocol: RepeatabilityProtocol) -> None:
        """Put the finger and the speaker into ``condition`` (holding at ``pose``, torque off, silence)."""
        if condition == "holding":
            self.audio.speaker_on = True
            if not self.bus.torque_enabled:
                self.bus.enable_torque()
            self.bus.move_to(pose)
            time.sleep(self.cfg.trajectory.dwell_s)
            return
        if self.bus.torque_enabled or condition == "torque_off":
            self.bus.disable_torque(strict=True)     # raises unless every servo reads Torque Enable 0 back
            time.sleep(protocol.rest_s)
        self.audio.speaker_on = condition != "silence"

    def clip(self, i: int, group: int, condition: str):
        from ..data import Sample

        ref = self.audio.has_reference
        got = _with_retries(f"clip {i}", lambda: self.audio.record(with_reference=ref), AudioOverflowError,
                            lambda: setattr(self.result, "audio_retries", self.result.audio_retries + 1))
        clip, drive = got if ref else (got, None)
        health = self.mics.check(i, clip)
        positions = self.bus.read_positions()
        if condition == "holding":
            self.bus.check_hardware_errors()
        obs = _with_retries(f"clip {i}", lambda: self.processor.process(self.camera.capture(), reference=self.reference),
                            ValueError, lambda: setattr(self.result, "cloud_retries", self.result.cloud_retries + 1))
        if obs.keypoint_visible.any():
            self.reference = np.where(obs.keypoint_visible[:, None], obs.keypoints,
                                      np.nan if self.reference is None else self.reference)
        sample = Sample(audio=clip, servo_positions=positions, keypoints=obs.keypoints,
                        keypoint_visible=obs.keypoint_visible, cloud=obs.cloud,
                        timestamp=self.t_offset + time.monotonic() - self.t_start, trajectory=int(group), contact=False,
                        mic_status=health.status, reference=drive)
        return sample, health


def _run(rec: _Recorder, writer, protocol: RepeatabilityProtocol, poses: np.ndarray, progress) -> None:
    conditions, groups = plan_conditions(protocol)
    state = None
    for i in range(len(writer), len(conditions)):
        condition, group = conditions[i], int(groups[i])
        if state != (condition, group):      # a new pose or condition (or the first clip of a resume)
            rec.set_state(condition, poses[group] if condition == "holding" else None, protocol)
            state = (condition, group)
        sample, health = rec.clip(i, group, condition)
        writer.append(sample)
        rec.result.n_written += 1
        rec.result.duration_s = time.monotonic() - rec.t_start
        if progress is not None:
            progress(len(writer), len(conditions), {"condition": condition, "group": group,
                                                    "bad_mics": len(health.problems)})


def collect_repeatability(config: CollectConfig, protocol: RepeatabilityProtocol, *, finger=None, camera=None,
                          audio_stream_factory=None,
                          progress: Callable[[int, int, dict], None] | None = None) -> CollectResult:
    """Record (or resume) the repeatability protocol into ``config.output`` (format v1).

    ``camera``, ``audio_stream_factory``, ``progress``: as :func:`poe.hardware.collect.collect`
    (``progress`` info adds the clip's ``condition`` and ``group``). Raises what that raises
    (a refused resume, a dead microphone before the first clip; whatever stopped the run, with
    ``torque_report``), and :class:`~poe.hardware.servos.ServoError` when torque off is not read back.
    """
    from ..data import DatasetWriter
    from ..finger import default_finger

    if not isinstance(protocol, RepeatabilityProtocol):
        raise TypeError(f"protocol: expected a RepeatabilityProtocol, got {type(protocol).__name__}")
    finger = default_finger() if finger is None else finger
    cfg = config
    path = _check_setup(cfg, finger)
    poses = plan_poses(cfg.servo, protocol)
    attr = _protocol_attr(protocol, poses)
    t_offset = 0.0
    if path.exists():
        _check_resume_protocol(path, attr)
        t_offset = _resume_state(path, cfg)
    result = CollectResult(path, 0, 0, 0.0)
    t_start = time.monotonic()
    audio = DuplexAudio(cfg.audio, stream_factory=audio_stream_factory)
    bus = ServoBus(cfg.servo)
    with torque_report_on_error(bus), audio, bus:
        bus.move_to(cfg.servo.home_positions)
        background, background_reference = record_background(audio)
        monitor = check_background(background, cfg)
        result.background_health = monitor.background_health
        cam = camera(bus) if callable(camera) and not hasattr(camera, "capture") else camera
        cam = DirectoryCamera(cfg.camera) if cam is None else cam
        with DatasetWriter(path, finger=finger, sr=cfg.audio.sr, background=background,
                           background_reference=background_reference, channel_map=list(cfg.audio.channel_map),
                           source="hardware", attrs={"collect_config": _config_dict(cfg), "protocol": attr},
                           resume=cfg.resume) as writer:
            result.n_before = len(writer)
            rec = _Recorder(cfg, audio, bus, cam, CloudProcessor(cfg.pointcloud, finger.keypoint_positions),
                            _MicWatch(monitor, result), result, t_offset)
            try:
                _run(rec, writer, protocol, poses, progress)
            finally:
                audio.speaker_on = True
    result.duration_s = time.monotonic() - t_start
    logger.info("repeatability: %d clips written (%d in file; %d poses x %d clips, torque off, silence)",
                result.n_written, result.n_total, protocol.n_poses, protocol.n_clips)
    return result
