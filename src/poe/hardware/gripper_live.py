"""``poe-live`` for a gripper: one mesh per finger from the N arrays, continuously.

After the start-up background (every finger's six microphones and loopback, 1.0 s, gated to the
finger's slot for ``slots``), a streaming :class:`~poe.models.gripper.GripperProprioceptor`
(``warm_start``: each finger's ShapeStream, or one ARAP batch from the previous meshes) gets the
samples since its last read (:meth:`~poe.models.gripper.GripperProprioceptor.push`: streaming
features, every FFT frame computed once, a set of meshes every ``hop_s``; of a backlog only the
newest ``max_backlog`` windows are solved), or for ``slots`` every ``hop_s`` the newest clip window
ending on a loop boundary (:meth:`GripperAudio.latest_window`, features of the whole window).
Frames are written as ``frame_<k>.npz`` (``meshes`` (N, n, 3) in the finger frames, ``palm``
(N, n, 3) in the palm frame, ``end_frame``, ``t``), each file whole (written, then renamed),
so Ctrl-C keeps every frame written. Finger i's model: ``<run>/finger_<i>/models/poe_m`` (a condition
folder of ``poe-eval --config configs/gripper_table.yaml``).
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Literal, Optional

import numpy as np

from ..finger.gripper import GripperConfig
from ..validation import check_float, check_int
from .gripper import GripperAudioConfig

__all__ = ["GripperLiveConfig", "GripperLiveStats", "run_gripper_live", "finger_runs"]

logger = logging.getLogger(__name__)


@dataclass
class GripperLiveConfig:
    """``poe-live`` for a gripper (``configs/gripper_live.yaml``).

    ``max_frames`` (0: no limit) and ``duration_s`` (0: until Ctrl-C) end the run; ``batch``,
    ``warm_start``, ``hop_s``, ``stream_iters`` (0: each model's ``poem.stream_max_iters``) and
    ``extrapolation`` go to the GripperProprioceptor (its defaults: 2 iterations, ``damped``);
    ``max_backlog``: windows solved per read when the loop fell behind (the newest; not for
    ``slots``).
    """

    run: Optional[Path] = None
    gripper: GripperConfig = field(default_factory=GripperConfig)
    audio: GripperAudioConfig = field(default_factory=GripperAudioConfig)
    hop_s: float = 1.0 / 30.0
    duration_s: float = 0.0
    max_frames: int = 0
    output: Optional[Path] = None
    save_every: int = 1
    report_every_s: float = 2.0
    batch: bool = True
    warm_start: Literal["rotations", "mesh"] = "rotations"
    stream_iters: int = 2
    extrapolation: Literal["linear", "damped", "none"] = "damped"
    max_backlog: int = 2

    def __post_init__(self) -> None:
        check_float("hop_s", self.hop_s)
        check_float("duration_s", self.duration_s, strict=False)
        check_int("max_frames", self.max_frames, minimum=0)
        check_int("save_every", self.save_every)
        check_int("stream_iters", self.stream_iters, minimum=0)
        check_int("max_backlog", self.max_backlog)
        if self.audio.n_fingers != self.gripper.n_fingers:
            raise ValueError(f"audio.channel_maps: expected {self.gripper.n_fingers} microphone maps (one per "
                             f"finger), got {self.audio.n_fingers}")


@dataclass
class GripperLiveStats:
    """What a run did: frames, milliseconds per frame (wall and CPU of the estimation), frames saved."""

    frames: int = 0
    saved: int = 0
    ms: list = field(default_factory=list)
    cpu_ms: list = field(default_factory=list)
    output: Optional[Path] = None

    def summary(self) -> str:
        if not self.frames:
            return "no frame"
        return (f"{self.frames} frames of {self.n_fingers} fingers, {np.median(self.ms):.1f} ms per frame (median; "
                f"CPU {np.median(self.cpu_ms):.1f} ms), {self.saved} saved" + (f" in {self.output}" if self.output else ""))

    n_fingers: int = 0


def finger_runs(run, n_fingers: int) -> list[Path]:
    """Finger i's model directory ``<run>/finger_<i>/models/poe_m`` (one line naming a missing one)."""
    runs = [Path(run) / f"finger_{i}" / "models" / "poe_m" for i in range(n_fingers)]
    missing = [str(r) for r in runs if not r.is_dir()]
    if missing:
        raise FileNotFoundError(f"run: no model for finger(s) {missing}; expected <run>/finger_<i>/models/poe_m "
                                "(a condition folder of poe-eval --config configs/gripper_table.yaml)")
    return runs


def _proprioceptor(cfg: GripperLiveConfig, models, background, refs):
    from ..audio.excitation import gate_slot
    from ..models.gripper import GripperProprioceptor, default_reference_rows
    from ..models.proprioceptor import Proprioceptor

    N, ex = cfg.gripper.n_fingers, cfg.audio.excitation
    props = []
    for i, m in enumerate(models):
        rows = default_reference_rows(i, N, m.input.config.other_drives)   # [i], or every drive, own first
        bg, ref = background[6 * i:6 * i + 6], refs[rows]
        if ex.scheme == "slots":
            bg = gate_slot(bg, cfg.audio.clip_samples, i, N, ex.slot_guard)
            ref = gate_slot(ref, cfg.audio.clip_samples, i, N, ex.slot_guard)
        props.append(Proprioceptor(m, bg, cfg.audio.sr, background_reference=ref if m.input.needs_reference else None))
    gp = GripperProprioceptor(props, excitation=ex, poses=cfg.gripper.mounting_poses(), stream=True, batch=cfg.batch,
                              warm_start=cfg.warm_start, stream_iters=cfg.stream_iters,
                              extrapolation=cfg.extrapolation, hop_s=cfg.hop_s)
    gp.warm_up()
    return gp


def _save(out: Path, k: int, meshes, poses, end: int, t: float) -> None:
    path = out / f"frame_{k:06d}.npz"
    tmp = out / f".frame_{k:06d}.tmp.npz"
    np.savez(tmp, meshes=np.stack(meshes), palm=np.stack([p.to_palm(V) for p, V in zip(poses, meshes)]),
             end_frame=end, t=t)
    os.replace(tmp, path)


def run_gripper_live(cfg: GripperLiveConfig, models=None, *, audio=None,
                     on_frame: Optional[Callable[[int, list], None]] = None) -> GripperLiveStats:
    """Run the live loop (see the module doc) until ``duration_s`` / ``max_frames`` / Ctrl-C.

    ``models``: N fitted POE-M models (default: loaded from ``cfg.run``); ``audio``: a
    :class:`GripperAudio` (default one on ``cfg.audio``); ``on_frame(k, meshes)`` after every frame.
    Ctrl-C (``KeyboardInterrupt``) propagates after the audio is stopped; every frame written is kept.
    """
    from ..models import load
    from .gripper_audio import GripperAudio

    N = cfg.gripper.n_fingers
    if models is None:
        if cfg.run is None:
            raise ValueError("run: the gripper models' folder is required (<run>/finger_<i>/models/poe_m)")
        models = [load(r) for r in finger_runs(cfg.run, N)]
    if len(models) != N:
        raise ValueError(f"models: expected {N} models (one per finger), got {len(models)}")
    audio = GripperAudio(cfg.audio) if audio is None else audio
    stats = GripperLiveStats(output=cfg.output, n_fingers=N)
    out = None if cfg.output is None else Path(cfg.output)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    with audio:
        background, refs = audio.background()
        gp = _proprioceptor(cfg, models, background, refs)
        logger.info("gripper live: %d fingers, %s excitation, background recorded", N, cfg.audio.excitation.scheme)
        slots = cfg.audio.excitation.scheme == "slots"
        windows = _slot_windows(cfg, audio, gp) if slots else _pushed_windows(cfg, audio, gp)
        t0 = last_report = time.monotonic()
        for meshes, end, ms, cpu_ms in windows:
            stats.ms.append(ms)
            stats.cpu_ms.append(cpu_ms)
            if out is not None and stats.frames % cfg.save_every == 0:
                _save(out, stats.frames, meshes, gp.poses, end, time.monotonic() - t0)
                stats.saved += 1
            if on_frame is not None:
                on_frame(stats.frames, meshes)
            stats.frames += 1
            if time.monotonic() - last_report >= cfg.report_every_s:
                logger.info("gripper live: %s", stats.summary())
                last_report = time.monotonic()
            if (cfg.max_frames and stats.frames >= cfg.max_frames) or (
                    cfg.duration_s and time.monotonic() - t0 >= cfg.duration_s):
                break
    return stats


def _slot_windows(cfg: GripperLiveConfig, audio, gp):
    """``slots``: every ``hop_s`` the newest clip window ending on a loop boundary, through
    :meth:`GripperProprioceptor.meshes`; yields ``(meshes, end_frame, ms, cpu_ms)``."""
    last_end = -1
    while True:
        rec, ref, end = audio.latest_window(cfg.audio.clip_samples)
        if end == last_end:
            time.sleep(min(cfg.hop_s, 0.005))
            continue
        last_end = end
        w0, c0 = time.perf_counter(), time.process_time()
        meshes = gp.meshes(rec, ref)
        yield meshes, end, 1000 * (time.perf_counter() - w0), 1000 * (time.process_time() - c0)
        wait = cfg.hop_s - (time.perf_counter() - w0)
        if wait > 0:
            time.sleep(wait)


def _pushed_windows(cfg: GripperLiveConfig, audio, gp):
    """Every other scheme: the samples since the last read go into :meth:`GripperProprioceptor.push`
    (streaming features, a window every ``hop_s``; of a backlog only the newest ``max_backlog``
    windows are solved); a gap in the samples (the input ring overran) restarts the streams. Yields
    ``(meshes, end_frame, ms, cpu_ms)``, the time of a push shared by its windows."""
    frame0 = frame = audio.frames_received
    timeout = max(2.0, 10 * cfg.hop_s)
    while True:
        rec, ref, end = audio.read_since(frame, timeout_s=timeout, with_reference=True)
        if end - rec.shape[1] > frame:   # samples lost: start the streams again at the oldest one kept
            logger.warning("gripper live: %d samples lost; the streams restart", end - rec.shape[1] - frame)
            gp.reset()
            frame0 = end - rec.shape[1]
        frame = end
        w0, c0 = time.perf_counter(), time.process_time()
        done = gp.push(rec, ref, newest=cfg.max_backlog)
        if not done:
            continue
        ms, cpu_ms = 1000 * (time.perf_counter() - w0) / len(done), 1000 * (time.process_time() - c0) / len(done)
        hop = gp.feature_streams[0].hop_samples
        for k, meshes in enumerate(done):
            yield meshes, frame0 + gp.latest_end - hop * (len(done) - 1 - k), ms, cpu_ms
