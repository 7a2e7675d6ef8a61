"""``poe-collect``: drive the servos, record audio and clouds, append format-v1 samples.

For every sample the servos move to the next target of a seeded random-waypoint
trajectory, dwell, the six microphones record one clip while the speaker plays
the excitation, the encoders are read and the camera's cloud is segmented into
the finger cloud and its seven key points.  Each sample is appended (and
flushed) on its own, so Ctrl-C, a crash or an unplugged servo loses no
completed sample and leaves the servos torque-off; running the same command
again resumes after the last completed sample, on the same trajectory.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .camera import DirectoryCamera
from .config import CollectConfig, ServoConfig, TrajectoryConfig
from .microphones import AudioOverflowError, DuplexAudio
from .pointclouds import CloudProcessor
from .servos import ServoBus

__all__ = ["plan_trajectory", "CollectResult", "collect"]

logger = logging.getLogger(__name__)

#: retries of a clip with an input overflow, or of a cloud without enough finger points
MAX_RETRIES = 3


def plan_trajectory(servo: ServoConfig, trajectory: TrajectoryConfig) -> tuple[np.ndarray, np.ndarray]:
    """The deterministic list of servo targets of a collection.

    From the home pose, uniform random waypoints inside the servo limits, each
    approached in ``steps_per_waypoint`` evenly spaced samples.

    Returns
    -------
    targets : (samples, n_servos) int64
        Goal positions (pulses), all inside ``[min_positions, max_positions]``.
    waypoint : (samples,) int64
        Index of the waypoint each sample moves toward (the sample's ``trajectory`` id).
    """
    rng = np.random.default_rng(trajectory.seed)
    lo = np.asarray(servo.min_positions, dtype=np.int64)
    hi = np.asarray(servo.max_positions, dtype=np.int64)
    current = np.asarray(servo.home_positions, dtype=np.float64)
    targets, ids, w = [], [], 0
    while len(targets) < trajectory.samples:
        goal = rng.integers(lo, hi + 1).astype(np.float64)
        for s in range(1, trajectory.steps_per_waypoint + 1):
            targets.append(np.round(current + (goal - current) * s / trajectory.steps_per_waypoint))
            ids.append(w)
        current, w = goal, w + 1
    return np.clip(np.array(targets[: trajectory.samples], dtype=np.int64), lo, hi), np.array(ids[: trajectory.samples])


@dataclass
class CollectResult:
    """What a collection run did.

    Attributes
    ----------
    path : Path
    n_before : int
        Completed samples in the file before this run (resume).
    n_written : int
        Samples appended by this run.
    duration_s : float
    audio_retries, cloud_retries : int
        Clips re-recorded after an input overflow; clouds re-captured.
    """

    path: Path
    n_before: int
    n_written: int
    duration_s: float
    audio_retries: int = 0
    cloud_retries: int = 0

    @property
    def n_total(self) -> int:
        return self.n_before + self.n_written

    @property
    def rate_hz(self) -> float:
        return self.n_written / self.duration_s if self.duration_s > 0 else 0.0


def _resume_state(path: Path, channel_map) -> float:
    """Timestamp of the last completed sample of an existing file (0 without one).

    Raises ValueError if the file was recorded with another channel map.
    """
    import h5py

    try:
        f = h5py.File(path, "r")
    except OSError:
        return 0.0
    with f:
        stored = f["audio"].attrs.get("channel_map") if "audio" in f else None
        if stored is not None and list(map(int, stored)) != list(channel_map):
            raise ValueError(f"{path}: cannot resume: recorded with audio.channel_map {list(map(int, stored))}, "
                             f"the config has {list(channel_map)}")
        try:
            n = int(f["samples"].attrs["n_samples"])
            return float(f["samples"]["timestamp"][n - 1]) if n else 0.0
        except (KeyError, IndexError):
            return 0.0


def collect(config: CollectConfig, *, finger=None, camera=None, audio_stream_factory=None,
            prompt: Callable[[str], str] | None = None,
            progress: Callable[[int, int, dict], None] | None = None) -> CollectResult:
    """Run (or resume) a collection as configured.

    Parameters
    ----------
    config : CollectConfig
    finger : poe.finger.Finger, optional
        Default :func:`poe.finger.default_finger`.
    camera : object with ``capture()``, optional
        Default :class:`~poe.hardware.camera.DirectoryCamera` on ``config.camera``.
        A callable ``camera(bus)`` is called with the connected bus to build one
        (e.g. a :class:`~poe.hardware.camera.SyntheticCamera` for dry runs).
    audio_stream_factory : callable, optional
        Passed to :class:`~poe.hardware.microphones.DuplexAudio`.
    prompt : callable, optional
        ``prompt(message) -> answer`` for the contact pauses (default ``input``).
    progress : callable, optional
        ``progress(done, total, info)`` after every sample.

    Returns
    -------
    CollectResult
    """
    from ..data import DatasetWriter, Sample
    from ..finger import default_finger

    finger = default_finger() if finger is None else finger
    cfg = config
    if cfg.audio.n_mics != finger.n_mics:
        raise ValueError(f"audio.channel_map: expected {finger.n_mics} channels (one per microphone), "
                         f"got {cfg.audio.n_mics}")
    if len(cfg.servo.ids) != 2:
        raise ValueError(f"servo.ids: expected 2 servos (one per bending plane), got {len(cfg.servo.ids)}")
    targets, waypoint = plan_trajectory(cfg.servo, cfg.trajectory)
    path = Path(cfg.output)
    if path.exists() and not cfg.resume:
        raise FileExistsError(f"{path} exists; set resume: true to continue it or choose another output")
    processor = CloudProcessor(cfg.pointcloud, finger.keypoint_positions)
    t_offset = _resume_state(path, cfg.audio.channel_map) if path.exists() else 0.0
    prompt = input if prompt is None else prompt
    t_start = time.monotonic()
    result = CollectResult(path, 0, 0, 0.0)

    audio = DuplexAudio(cfg.audio, stream_factory=audio_stream_factory)
    bus = ServoBus(cfg.servo)
    with audio, bus:
        home = bus.move_to(cfg.servo.home_positions)
        background = audio.background()
        logger.info("background recorded at home pose %s", home.tolist())
        cam = camera(bus) if callable(camera) and not hasattr(camera, "capture") else camera
        cam = DirectoryCamera(cfg.camera) if cam is None else cam
        with DatasetWriter(path, finger=finger, sr=cfg.audio.samplerate, background=background,
                           channel_map=list(cfg.audio.channel_map), source="hardware",
                           attrs={"collect_config": _config_dict(cfg)}, resume=cfg.resume) as writer:
            n_before = result.n_before = len(writer)
            if n_before:
                logger.info("resuming %s after %d completed samples", path, n_before)
            if n_before >= len(targets):
                logger.info("%s already holds %d samples; nothing to do", path, n_before)
            reference = None
            contact = False
            for i in range(n_before, len(targets)):
                every = cfg.trajectory.pause_every
                if every and i % every == 0 and i > 0:
                    answer = prompt(f"sample {i}: position the arm, then press Enter ('c' + Enter if it touches the finger): ")
                    contact = answer.strip().lower().startswith("c")
                bus.move_to(targets[i])
                time.sleep(cfg.trajectory.dwell_s)
                clip = None
                for attempt in range(MAX_RETRIES + 1):
                    try:
                        clip = audio.record()
                        break
                    except AudioOverflowError as exc:
                        if attempt == MAX_RETRIES:
                            raise
                        result.audio_retries += 1
                        logger.warning("sample %d: %s; recording the clip again", i, exc)
                positions = bus.read_positions()
                bus.check_hardware_errors()
                for attempt in range(MAX_RETRIES + 1):
                    try:
                        observation = processor.process(cam.capture(), reference=reference)
                        break
                    except ValueError as exc:
                        if attempt == MAX_RETRIES:
                            raise
                        result.cloud_retries += 1
                        logger.warning("sample %d: %s; capturing again", i, exc)
                if observation.keypoint_visible.any():
                    reference = np.where(observation.keypoint_visible[:, None], observation.keypoints,
                                         np.nan if reference is None else reference)
                writer.append(Sample(
                    audio=clip, servo_positions=positions, keypoints=observation.keypoints,
                    keypoint_visible=observation.keypoint_visible, cloud=observation.cloud,
                    timestamp=t_offset + time.monotonic() - t_start, trajectory=int(waypoint[i]), contact=contact,
                ))
                result.n_written += 1
                result.duration_s = time.monotonic() - t_start
                if progress is not None:
                    progress(len(writer), len(targets), {
                        "visible": int(observation.keypoint_visible.sum()),
                        "points": len(observation.cloud),
                        "overflows": audio.input_overflows,
                    })
    result.duration_s = time.monotonic() - t_start
    logger.info("collection: %d samples written (%d in file), %.2f samples/s", result.n_written, result.n_total,
                result.rate_hz)
    return result


def _config_dict(cfg: CollectConfig) -> dict:
    from ..config import config_to_dict

    return config_to_dict(cfg)
