"""``poe-collect``: drive the servos, record audio and clouds, append format-v1 samples.

For every sample the servos move to the next target of a seeded random-waypoint
trajectory, dwell, the six microphones record one clip while the speaker plays
the excitation, the encoders are read and the camera's cloud is segmented into
the finger cloud and its seven key points.  Each sample is appended (and
flushed) on its own, so Ctrl-C, a crash or an unplugged servo loses no
completed sample and leaves the servos torque-off; running the same command
again resumes after the last completed sample, on the same trajectory; a resume
with settings that change the data (trajectory, servo, audio, camera, point-cloud
settings or the channel map) is refused, naming the differing fields, unless forced
(``force_resume`` / ``poe-collect --force``).

Microphone health (:class:`poe.audio.MicHealthMonitor`): the start-up background is checked first,
and a microphone dead in it stops the run before the first sample (:class:`BadMicrophoneError`)
unless ``allow_bad_mics`` (``poe-collect --allow-bad-mics``); every clip is then checked against
the background, its statuses are stored in ``samples/mic_status``, and a warning is logged when a
microphone's status changes to a bad one (not for every sample).

(Over 400 lines: the run, its resume checks and its microphone checks; the resume checks,
``resume_differences`` and helpers, are the part to move out first.)
"""

from __future__ import annotations

import logging
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, TypeVar

import numpy as np

from ..audio.health import MicHealth, MicHealthMonitor
from ..audio.mics import mic_name
from .camera import DirectoryCamera
from .config import CollectConfig, CollectTrajectoryConfig, ServoBusConfig
from .microphones import AudioOverflowError, DuplexAudio
from .pointclouds import CloudProcessor
from .servos import ServoBus

__all__ = ["plan_trajectory", "CollectResult", "ResumeMismatchError", "BadMicrophoneError", "check_background",
           "collect", "resume_differences"]

logger = logging.getLogger(__name__)

#: retries of a clip with an input overflow, or of a cloud without enough finger points
MAX_RETRIES = 3

#: settings that do not change the recorded data: they may differ between a run and its resume
RESUME_IGNORED = frozenset({
    "output", "resume", "force_resume", "allow_bad_mics", "progress", "trajectory.samples",
    "servo.port", "servo.retries", "servo.latency_timer_ms", "servo.move_timeout_s", "servo.reboot_on_error",
    "servo.write_limits_to_eeprom",
    "audio.device", "audio.latency", "audio.blocksize", "audio.max_overflows", "audio.samplerate",
    "camera.directory", "camera.timeout_s", "camera.poll_s",
})

T = TypeVar("T")


class ResumeMismatchError(ValueError):
    """The output file was recorded with settings that change the data (raised before anything moves)."""


class BadMicrophoneError(ValueError):
    """A microphone is dead in the start-up background (raised before the first sample is recorded)."""


def plan_trajectory(servo: ServoBusConfig, trajectory: CollectTrajectoryConfig) -> tuple[np.ndarray, np.ndarray]:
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
    mic_problem_samples : int
        Samples of this run with at least one microphone not ``"ok"``.
    background_health : MicHealth or None
        The start-up background's microphone health (None if the run stopped before it).
    """

    path: Path
    n_before: int
    n_written: int
    duration_s: float
    audio_retries: int = 0
    cloud_retries: int = 0
    mic_problem_samples: int = 0
    background_health: MicHealth | None = None

    @property
    def n_total(self) -> int:
        return self.n_before + self.n_written

    @property
    def rate_hz(self) -> float:
        return self.n_written / self.duration_s if self.duration_s > 0 else 0.0


def _flatten(tree, prefix: str = "") -> dict:
    if not isinstance(tree, dict):
        return {prefix: tree}
    out = {}
    for key, value in tree.items():
        out.update(_flatten(value, f"{prefix}.{key}" if prefix else str(key)))
    return out


def _normalise(values: dict) -> dict:
    """Old spellings of a stored config as today's (``audio.samplerate`` -> ``audio.sr``, ``white_noise``)."""
    values = dict(values)
    sr = values.pop("audio.samplerate", None)
    if sr is not None:
        values["audio.sr"] = sr
    if values.get("audio.excitation") == "white_noise":
        values["audio.excitation"] = "white"
    return {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}


def resume_differences(stored: dict, config: CollectConfig) -> list[str]:
    """Settings that change the data and differ between a file's stored collect config and ``config``.

    Parameters
    ----------
    stored : dict
        The ``collect_config`` the file was recorded with (``user_attrs`` of the file).
    config : CollectConfig

    Returns
    -------
    list of str
        ``"trajectory.seed: file 0, config 1"``, ... (sorted; empty when the resume is safe).
        Settings in :data:`RESUME_IGNORED` and settings only one side knows are not compared.
    """
    old = _normalise(_flatten(stored))
    new = _normalise(_flatten(_config_dict(config)))
    return [f"{key}: file {old[key]!r}, config {new[key]!r}" for key in sorted(old.keys() & new.keys())
            if key not in RESUME_IGNORED and old[key] != new[key]]


def _resume_state(path: Path, config: CollectConfig) -> float:
    """Timestamp of the last completed sample of an existing file (0 without one).

    Raises ValueError if the file was recorded with another channel map, or (unless
    ``config.force_resume``) with other settings that change the data.
    """
    from ..data import PoeDataset

    try:
        ds = PoeDataset(path)
    except (OSError, ValueError):  # no completed sample yet (or not a dataset): the writer decides
        return 0.0
    with ds:
        channel_map = list(config.audio.channel_map)
        if list(map(int, ds.channel_map)) != channel_map:
            raise ResumeMismatchError(f"{path}: cannot resume: recorded with audio.channel_map {list(map(int, ds.channel_map))}, "
                             f"the config has {channel_map}")
        if bool(getattr(ds, "has_reference", False)) != (config.audio.n_reference > 0):
            raise ResumeMismatchError(f"{path}: cannot resume: recorded {'with' if ds.has_reference else 'without'} the "
                                      f"speaker drive (samples/reference), the config has audio.reference_channels "
                                      f"{list(config.audio.reference_channels)}")
        differences = resume_differences(ds.attrs.get("collect_config", {}), config)
        if differences and not config.force_resume:
            raise ResumeMismatchError(f"{path}: cannot resume: recorded with other settings ({'; '.join(differences)}); "
                             "use the file's settings, another output, or force it (force_resume: true, "
                             "poe-collect --force)")
        if differences:
            logger.warning("%s: resuming although these settings differ (forced): %s", path, "; ".join(differences))
        return float(ds.timestamp[-1]) if len(ds) else 0.0


def _with_retries(what: str, func: Callable[[], T], retry_on: type[BaseException], count: Callable[[], None]) -> T:
    """``func()``, retried up to :data:`MAX_RETRIES` times on ``retry_on`` (``count()`` per retry)."""
    for attempt in range(MAX_RETRIES + 1):
        try:
            return func()
        except retry_on as exc:
            if attempt == MAX_RETRIES:
                raise
            count()
            logger.warning("%s: %s; trying again (%d/%d)", what, exc, attempt + 1, MAX_RETRIES)
    raise AssertionError("unreachable")  # pragma: no cover


class _Quiet(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return False


def check_background(background, cfg: CollectConfig) -> MicHealthMonitor:
    """The run's microphone health monitor; a microphone dead in ``background`` stops the run.

    Parameters
    ----------
    background : (n_mics, n_bg) int16 or float32
        The start-up background recording.
    cfg : CollectConfig

    Returns
    -------
    MicHealthMonitor
        Its ``background_health`` is logged (a warning unless every microphone is ok).

    Raises
    ------
    BadMicrophoneError
        One line naming the dead microphone(s), unless ``cfg.allow_bad_mics``.
    """
    health_logger = logging.getLogger(MicHealthMonitor.__module__)
    quiet = _Quiet()
    health_logger.addFilter(quiet)  # the collector reports the background's health itself, once
    try:
        monitor = MicHealthMonitor(background, cfg.audio.sr)
    finally:
        health_logger.removeFilter(quiet)
    health = monitor.background_health
    dead = ", ".join(mic_name(k) for k in health.channels("dead"))
    if dead and not cfg.allow_bad_mics:
        raise BadMicrophoneError(f"background: {health.summary()}: refusing to collect with a dead microphone "
                                 f"({dead}); check its capsule and wiring, or collect anyway (allow_bad_mics: true, "
                                 "poe-collect --allow-bad-mics)")
    if health.ok:
        logger.info("background: %s", health.summary())
    else:
        logger.warning("background: %s%s; every sample's microphones are checked and marked", health.summary(),
                       f"; collecting anyway with {dead} dead (allow_bad_mics)" if dead else "")
    return monitor


class _MicWatch:
    """Checks every clip; logs a microphone's status only when it changes (a warning if to a bad one)."""

    def __init__(self, monitor: MicHealthMonitor, result: CollectResult) -> None:
        self.monitor, self.result = monitor, result
        self.last = monitor.background_health.status

    def check(self, i: int, clip) -> MicHealth:
        health = self.monitor.check(clip)
        changed = [k for k, (a, b) in enumerate(zip(self.last, health.status)) if a != b]
        if any(health.status[k] != "ok" for k in changed):
            logger.warning("sample %d: %s (logged again only when a microphone's status changes)", i, health.summary())
        elif changed:
            logger.info("sample %d: %s ok again; %s", i, ", ".join(mic_name(k) for k in changed), health.summary())
        self.last = health.status
        if not health.ok:
            self.result.mic_problem_samples += 1
        return health


@contextmanager
def torque_report_on_error(bus):
    """Attach what switching the torque off did (``bus.torque_report``, read back servo by servo) to
    any exception that leaves the block; wrap the ``with bus`` block, so that the bus has closed."""
    try:
        yield
    except BaseException as exc:
        try:
            exc.torque_report = list(bus.torque_report)
        except AttributeError:  # pragma: no cover - an exception type without attributes
            pass
        raise


def record_background(audio: DuplexAudio):
    """``(background (m, n), reference (1, n) or None)``: the start-up background, with the drive's
    reference when the array records it."""
    got = audio.background(with_reference=audio.has_reference)
    return got if audio.has_reference else (got, None)


def _check_setup(cfg: CollectConfig, finger) -> Path:
    if cfg.audio.n_mics != finger.n_mics:
        raise ValueError(f"audio.channel_map: expected {finger.n_mics} channels (one per microphone), "
                         f"got {cfg.audio.n_mics}")
    if len(cfg.servo.ids) != 2:
        raise ValueError(f"servo.ids: expected 2 servos (one per bending plane), got {len(cfg.servo.ids)}")
    path = Path(cfg.output)
    if path.exists() and not cfg.resume:
        raise FileExistsError(f"{path} exists; set resume: true to continue it or choose another output")
    return path


class _Session:
    """One collection run on connected hardware: records and appends samples ``start..end``."""

    def __init__(self, cfg: CollectConfig, audio, bus, camera, processor, writer, result: CollectResult,
                 prompt: Callable[[str], str], progress, t_offset: float, mics: _MicWatch) -> None:
        self.cfg, self.audio, self.bus, self.camera, self.processor = cfg, audio, bus, camera, processor
        self.writer, self.result, self.prompt, self.progress = writer, result, prompt, progress
        self.mics = mics
        self.store_mic_status = writer.has_mic_status is not False
        if not self.store_mic_status:
            logger.warning("%s has no samples/mic_status (recorded before poe stored microphone health): "
                           "resuming without it; microphone health is checked and logged only", writer.path)
        self.t_offset, self.t_start = t_offset, time.monotonic()
        self.reference = None
        self.contact = False

    def _count_audio(self) -> None:
        self.result.audio_retries += 1

    def _count_cloud(self) -> None:
        self.result.cloud_retries += 1

    def record_sample(self, i: int, target, trajectory_id: int):
        """Move to ``target``, record the clip, read the encoders, capture and segment the cloud."""
        from ..data import Sample

        every = self.cfg.trajectory.pause_every
        if every and i % every == 0 and i > 0:
            answer = self.prompt(f"sample {i}: position the arm, then press Enter ('c' + Enter if it touches the finger): ")
            self.contact = answer.strip().lower().startswith("c")
        self.bus.move_to(target)
        time.sleep(self.cfg.trajectory.dwell_s)
        ref = self.audio.has_reference  # the speaker drive of the same samples (audio.reference_channels)
        got = _with_retries(f"sample {i}", lambda: self.audio.record(with_reference=ref), AudioOverflowError,
                            self._count_audio)
        clip, drive = got if ref else (got, None)
        health = self.mics.check(i, clip)
        positions = self.bus.read_positions()
        self.bus.check_hardware_errors()
        observation = _with_retries(f"sample {i}", lambda: self.processor.process(self.camera.capture(), reference=self.reference),
                                    ValueError, self._count_cloud)
        if observation.keypoint_visible.any():
            self.reference = np.where(observation.keypoint_visible[:, None], observation.keypoints,
                                      np.nan if self.reference is None else self.reference)
        sample = Sample(audio=clip, servo_positions=positions, keypoints=observation.keypoints,
                        keypoint_visible=observation.keypoint_visible, cloud=observation.cloud,
                        timestamp=self.t_offset + time.monotonic() - self.t_start, trajectory=trajectory_id,
                        contact=self.contact, mic_status=health.status if self.store_mic_status else None,
                        reference=drive)
        return sample, observation, health

    def run(self, targets: np.ndarray, waypoint: np.ndarray) -> None:
        for i in range(len(self.writer), len(targets)):
            sample, observation, health = self.record_sample(i, targets[i], int(waypoint[i]))
            self.writer.append(sample)
            self.result.n_written += 1
            self.result.duration_s = time.monotonic() - self.t_start
            if self.progress is not None:
                self.progress(len(self.writer), len(targets), {
                    "visible": int(observation.keypoint_visible.sum()),
                    "points": len(observation.cloud),
                    "overflows": self.audio.input_overflows,
                    "bad_mics": len(health.problems),
                })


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

    Raises
    ------
    ResumeMismatchError
        Before anything moves, for a resume with other settings (see :func:`resume_differences`).
    BadMicrophoneError
        After the background, before the first sample (and before a new file is created), for a
        microphone dead in the background, unless ``config.allow_bad_mics`` (see
        :func:`check_background`).
    BaseException
        Whatever stopped the run (``KeyboardInterrupt``, a :class:`~poe.hardware.servos.ServoError`,
        ...), with attribute ``torque_report``: one :class:`~poe.hardware.servos.TorqueOff` per
        servo, what switching torque off did (read back from the servos).
    """
    from ..data import DatasetWriter
    from ..finger import default_finger

    finger = default_finger() if finger is None else finger
    cfg = config
    path = _check_setup(cfg, finger)
    targets, waypoint = plan_trajectory(cfg.servo, cfg.trajectory)
    processor = CloudProcessor(cfg.pointcloud, finger.keypoint_positions)
    t_offset = _resume_state(path, cfg) if path.exists() else 0.0
    result = CollectResult(path, 0, 0, 0.0)
    t_start = time.monotonic()
    audio = DuplexAudio(cfg.audio, stream_factory=audio_stream_factory)
    bus = ServoBus(cfg.servo)
    with torque_report_on_error(bus), audio, bus:
        home = bus.move_to(cfg.servo.home_positions)
        background, background_reference = record_background(audio)
        logger.info("background recorded at home pose %s", home.tolist())
        monitor = check_background(background, cfg)
        result.background_health = monitor.background_health
        cam = camera(bus) if callable(camera) and not hasattr(camera, "capture") else camera
        cam = DirectoryCamera(cfg.camera) if cam is None else cam
        with DatasetWriter(path, finger=finger, sr=cfg.audio.sr, background=background,
                           background_reference=background_reference,
                           channel_map=list(cfg.audio.channel_map), source="hardware",
                           attrs={"collect_config": _config_dict(cfg)}, resume=cfg.resume) as writer:
            result.n_before = len(writer)
            if result.n_before:
                logger.info("resuming %s after %d completed samples", path, result.n_before)
            if result.n_before >= len(targets):
                logger.info("%s already holds %d samples; nothing to do", path, result.n_before)
            _Session(cfg, audio, bus, cam, processor, writer, result, input if prompt is None else prompt,
                     progress, t_offset, _MicWatch(monitor, result)).run(targets, waypoint)
    result.duration_s = time.monotonic() - t_start
    logger.info("collection: %d samples written (%d in file), %.2f samples/s", result.n_written, result.n_total,
                result.rate_hz)
    return result


def _config_dict(cfg: CollectConfig) -> dict:
    from ..config import config_to_dict

    return config_to_dict(cfg)
