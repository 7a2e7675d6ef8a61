"""``poe-collect`` for a gripper: one bus of 2N servos, N arrays, N cameras -> a gripper dataset.

For every sample the 2N servos move to the next target of a seeded random-waypoint trajectory
(:func:`poe.hardware.collect.plan_trajectory` on the bus of all fingers), dwell, every finger's six
microphones and its loopback record one clip while the N speakers play the excitation scheme
(:class:`~poe.hardware.gripper_audio.GripperAudio`), the encoders are read, and finger i's camera
cloud is segmented into its finger cloud and seven key points (finger i's frame: its own camera
calibration). The output is a gripper dataset (data/README.md, "Gripper datasets"): one format-v1
file per finger, ``gripper.json`` and ``grasp.npz`` (no known object on hardware: NaN rows).

Nothing is lost on Ctrl-C: a sample is first recorded for every finger, then appended to the N
files and the manifest with SIGINT held back (the interrupt takes effect right after), so the files
always hold the same completed samples; rerunning the same command resumes after them (the
single-finger collector's resume rules: settings that change the data are refused unless
``force_resume``). The servos are left torque-off on any exit (``torque_report`` on the exception).
"""

from __future__ import annotations

import json
import logging
import os
import signal
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Callable, Optional

import numpy as np

from ..data.gripper import GRASP_FILE, MANIFEST, finger_file
from ..finger.gripper import GripperConfig
from .collect import MAX_RETRIES, CollectResult, ResumeMismatchError, _MicWatch, _with_retries, check_background
from .collect import plan_trajectory, resume_differences, torque_report_on_error
from .config import CollectTrajectoryConfig, PointCloudConfig, RGBDCameraConfig, ServoBusConfig
from .gripper import GripperAudioConfig, GripperHardwareConfig
from .microphones import AudioOverflowError

__all__ = ["GripperCollectConfig", "collect_gripper", "MAX_RETRIES"]

logger = logging.getLogger(__name__)

#: gripper settings that do not change the data, besides :data:`poe.hardware.collect.RESUME_IGNORED`
_RESUME_IGNORED = ("audio.output_devices:",)


@dataclass
class GripperCollectConfig:
    """``poe-collect`` for a gripper (``configs/gripper_collect.yaml``).

    ``output`` is a directory. ``servo`` is the bus (port, baud rate) and one finger's two limits /
    home positions (every finger's, :meth:`GripperHardwareConfig.servo_bus_config`); the ids come from
    ``gripper.servo_ids``. Finger i's clouds appear in ``camera.directory / finger_<i>``; its camera
    calibration is ``calibrations[i]`` (empty: ``pointcloud.calibration`` for every finger).
    """

    output: Path = Path("data/gripper_hardware")
    gripper: GripperConfig = field(default_factory=GripperConfig)
    servo: ServoBusConfig = field(default_factory=ServoBusConfig)
    audio: GripperAudioConfig = field(default_factory=GripperAudioConfig)
    camera: RGBDCameraConfig = field(default_factory=RGBDCameraConfig)
    pointcloud: PointCloudConfig = field(default_factory=PointCloudConfig)
    calibrations: tuple[Path, ...] = ()
    trajectory: CollectTrajectoryConfig = field(default_factory=CollectTrajectoryConfig)
    resume: bool = True
    force_resume: bool = False
    allow_bad_mics: bool = False
    progress: bool = True

    def __post_init__(self) -> None:
        self.output = Path(self.output)
        self.calibrations = tuple(Path(c) for c in self.calibrations)
        if self.calibrations and len(self.calibrations) != self.gripper.n_fingers:
            raise ValueError(f"calibrations: expected {self.gripper.n_fingers} files (one per finger) or none, "
                             f"got {len(self.calibrations)}")
        self.hardware()   # the audio maps match the fingers

    def hardware(self) -> GripperHardwareConfig:
        return GripperHardwareConfig(gripper=self.gripper, servo=self.servo, audio=self.audio)


@contextmanager
def _sigint_held():
    """Hold SIGINT back (main thread only) until the block ends, then raise it: a sample is written whole."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got = []
    old = signal.signal(signal.SIGINT, lambda s, f: got.append(s))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
    if got:
        raise KeyboardInterrupt


def _write_json_atomic(path: Path, data) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, default=str))
    os.replace(tmp, path)


class _GripperFiles:
    """The N writers, ``grasp.npz`` and ``gripper.json`` of one output directory."""

    def __init__(self, cfg: GripperCollectConfig, fingers, backgrounds, refs) -> None:
        from ..config import config_to_dict
        from ..data import DatasetWriter

        self.cfg, self.out = cfg, cfg.output
        self.out.mkdir(parents=True, exist_ok=True)
        cd = config_to_dict(cfg)
        self.writers = []
        try:
            for i, f in enumerate(fingers):
                self.writers.append(DatasetWriter(
                    self.out / finger_file(i), finger=f, sr=cfg.audio.sr, background=backgrounds[i],
                    background_reference=refs[i], channel_map=list(cfg.audio.channel_maps[i]), source="hardware",
                    attrs={"collect_config": cd, "finger_index": i}, resume=cfg.resume))
        except BaseException:
            self.close()
            raise
        n = {len(w) for w in self.writers}
        if len(n) != 1:
            self.close()
            raise ResumeMismatchError(f"{self.out}: cannot resume: the finger files hold different numbers of samples "
                                      f"({[len(w) for w in self.writers]}); the directory was not written by one run")
        self.rows, self.seconds = self._load_grasp(len(self.writers[0]))
        self.manifest = {"format": "poe-gripper-1", "source": "hardware", "config": cd,
                         "n_fingers": cfg.gripper.n_fingers, "n_samples": len(self), "files":
                         [finger_file(i) for i in range(cfg.gripper.n_fingers)],
                         "mounting_poses": [{"rotation": p.rotation.tolist(), "translation": p.translation.tolist()}
                                            for p in cfg.gripper.mounting_poses()],
                         "units": {"length": "mm", "poses": "finger frame -> palm frame, p_palm = R p + t"}}
        self._write_index()

    def _load_grasp(self, n: int):
        path = self.out / GRASP_FILE
        rows, seconds = [], []
        if n and path.is_file():
            with np.load(path) as z:
                rows, seconds = list(z["object"][:n]), list(z["seconds"][:n])
        pad = n - len(rows)
        return rows + [np.full(16, np.nan)] * pad, seconds + [0.0] * pad

    def __len__(self) -> int:
        return len(self.writers[0]) if self.writers else 0

    def _write_index(self) -> None:
        tmp = self.out / (GRASP_FILE + ".tmp.npz")
        np.savez(tmp, object=np.asarray(self.rows, np.float64).reshape(-1, 16), seconds=np.asarray(self.seconds))
        os.replace(tmp, self.out / GRASP_FILE)
        self.manifest["n_samples"] = len(self)
        _write_json_atomic(self.out / MANIFEST, self.manifest)

    def append(self, samples, seconds: float) -> None:
        """Finger i's sample ``samples[i]`` to every file, and the index, with SIGINT held back."""
        with _sigint_held():
            for w, s in zip(self.writers, samples):
                w.append(s)
            self.rows.append(np.full(16, np.nan))
            self.seconds.append(float(seconds))
            self._write_index()

    def close(self) -> None:
        for w in self.writers:
            w.close()


def _resume_offset(cfg: GripperCollectConfig) -> float:
    """Timestamp of the last completed sample (0 without one); refuses a resume with other settings."""
    from ..data import PoeDataset

    path = cfg.output / finger_file(0)
    if not path.exists():
        return 0.0
    if not cfg.resume:
        raise FileExistsError(f"{cfg.output} holds a gripper recording; set resume: true to continue it or choose "
                              "another output")
    try:
        ds = PoeDataset(path)
    except (OSError, ValueError):
        return 0.0
    with ds:
        diff = [d for d in resume_differences(ds.attrs.get("collect_config", {}), cfg)
                if not d.startswith(_RESUME_IGNORED)]
        if diff and not cfg.force_resume:
            raise ResumeMismatchError(f"{cfg.output}: cannot resume: recorded with other settings ({'; '.join(diff)}); "
                                      "use the file's settings, another output, or force it (force_resume: true, "
                                      "poe-collect --force)")
        if diff:
            logger.warning("%s: resuming although these settings differ (forced): %s", cfg.output, "; ".join(diff))
        return float(ds.timestamp[-1]) if len(ds) else 0.0


def _processors(cfg: GripperCollectConfig, finger):
    from dataclasses import replace

    from .pointclouds import CloudProcessor

    cals = cfg.calibrations or (cfg.pointcloud.calibration,) * cfg.gripper.n_fingers
    return [CloudProcessor(replace(cfg.pointcloud, calibration=c), finger.keypoint_positions) for c in cals]


def _cameras(cfg: GripperCollectConfig, camera, bus):
    from dataclasses import replace

    from .camera import DirectoryCamera

    N = cfg.gripper.n_fingers
    if camera is None:
        return [DirectoryCamera(replace(cfg.camera, directory=Path(cfg.camera.directory) / f"finger_{i}"))
                for i in range(N)]
    if callable(camera) and not isinstance(camera, (list, tuple)):
        return [camera(bus, i) for i in range(N)]
    cams = list(camera)
    if len(cams) != N:
        raise ValueError(f"camera: expected {N} cameras (one per finger), got {len(cams)}")
    return cams


class _Session:
    """One run on connected hardware: records and appends samples ``len(files)..end``."""

    def __init__(self, cfg, audio, bus, cameras, processors, files, result, monitors, progress, t_offset):
        self.cfg, self.audio, self.bus, self.cameras, self.processors = cfg, audio, bus, cameras, processors
        self.files, self.result, self.progress = files, result, progress
        self.mics = [_MicWatch(m, result) for m in monitors]
        self.t_offset, self.t_start = t_offset, time.monotonic()
        self.references = [None] * cfg.gripper.n_fingers

    def _count_audio(self) -> None:
        self.result.audio_retries += 1

    def _count_cloud(self) -> None:
        self.result.cloud_retries += 1

    def record(self, k: int, target, trajectory_id: int) -> list:
        """Move, record every finger's clip and cloud; finger i's :class:`~poe.data.Sample`."""
        from ..data import Sample

        t0 = time.monotonic()
        self.bus.move_to(target)
        time.sleep(self.cfg.trajectory.dwell_s)
        rec, refs = _with_retries(f"sample {k}", self.audio.clip, AudioOverflowError, self._count_audio)
        positions = self.bus.read_positions()
        self.bus.check_hardware_errors()
        t = self.t_offset + time.monotonic() - self.t_start
        out = []
        for i in range(self.cfg.gripper.n_fingers):
            clip, ref = rec[6 * i:6 * i + 6], refs[i:i + 1]
            health = self.mics[i].check(k, clip)   # counts finger samples with a microphone not ok
            obs = _with_retries(f"sample {k} finger {i}", lambda: self.processors[i].process(
                self.cameras[i].capture(), reference=self.references[i]), ValueError, self._count_cloud)
            if obs.keypoint_visible.any():
                self.references[i] = np.where(obs.keypoint_visible[:, None], obs.keypoints,
                                              np.nan if self.references[i] is None else self.references[i])
            out.append(Sample(audio=clip, servo_positions=positions[2 * i:2 * i + 2], keypoints=obs.keypoints,
                              keypoint_visible=obs.keypoint_visible, cloud=obs.cloud, timestamp=t,
                              trajectory=trajectory_id, contact=False, mic_status=health.status, reference=ref))
        self.last_seconds = time.monotonic() - t0
        return out

    def run(self, targets, waypoint) -> None:
        for k in range(len(self.files), len(targets)):
            samples = self.record(k, targets[k], int(waypoint[k]))
            self.files.append(samples, self.last_seconds)
            self.result.n_written += 1
            self.result.duration_s = time.monotonic() - self.t_start
            if self.progress is not None:
                self.progress(len(self.files), len(targets), {"overflows": self.audio.input_overflows})


def collect_gripper(config: GripperCollectConfig, *, finger=None, camera=None, audio_stream_factory=None,
                    output_factory=None, progress: Optional[Callable[[int, int, dict], None]] = None) -> CollectResult:
    """Run (or resume) a gripper collection as configured; returns a :class:`CollectResult`.

    ``camera``: None (a :class:`DirectoryCamera` per finger), a list of N objects with ``capture()``,
    or ``camera(bus, i)`` building finger i's (e.g. a :class:`SyntheticCamera` for dry runs).
    ``audio_stream_factory`` / ``output_factory``: see :class:`GripperAudio`. Raises as
    :func:`poe.hardware.collect.collect` (``ResumeMismatchError`` before anything moves,
    ``BadMicrophoneError`` after the background; whatever stopped the run, with ``torque_report``).
    """
    from ..finger import default_finger
    from .gripper_audio import GripperAudio
    from .servos import ServoBus

    cfg = config
    finger = default_finger() if finger is None else finger
    hw = cfg.hardware()
    bus_cfg = hw.servo_bus_config()
    targets, waypoint = plan_trajectory(bus_cfg, cfg.trajectory)
    processors = _processors(cfg, finger)
    t_offset = _resume_offset(cfg)
    result = CollectResult(cfg.output, 0, 0, 0.0)
    t_start = time.monotonic()
    audio = GripperAudio(cfg.audio, stream_factory=audio_stream_factory, output_factory=output_factory)
    bus = ServoBus(bus_cfg)
    with torque_report_on_error(bus), audio, bus:
        bus.move_to(bus_cfg.home_positions)
        rec, refs = audio.background()
        N = cfg.gripper.n_fingers
        bgs, bg_refs = [rec[6 * i:6 * i + 6] for i in range(N)], [refs[i:i + 1] for i in range(N)]
        check = SimpleNamespace(audio=SimpleNamespace(sr=cfg.audio.sr), allow_bad_mics=cfg.allow_bad_mics)
        monitors = [check_background(b, check) for b in bgs]
        result.background_health = monitors[0].background_health
        cams = _cameras(cfg, camera, bus)
        files = _GripperFiles(cfg, [finger] * N, bgs, bg_refs)
        try:
            result.n_before = len(files)
            if result.n_before:
                logger.info("resuming %s after %d completed samples", cfg.output, result.n_before)
            _Session(cfg, audio, bus, cams, processors, files, result, monitors, progress, t_offset).run(
                targets, waypoint)
        finally:
            files.close()
    result.duration_s = time.monotonic() - t_start
    logger.info("gripper collection: %d samples written (%d in %s), %.2f samples/s", result.n_written, result.n_total,
                cfg.output, result.rate_hz)
    return result
