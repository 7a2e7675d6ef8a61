"""The state machine of :func:`poe.hardware.live.run_live`: read the newest samples, push them through
the streaming features, turn every ready window into a shape, time each stage.

Timing: ``latency_ms`` per stage is wall time; ``cpu_ms`` is the loop thread's CPU time
(``time.thread_time``) per shape, so the audio thread (the replay, or PortAudio's callback) is not
counted; ``newest_to_mesh_ms`` is from the moment a window's newest sample arrived
(:meth:`poe.hardware.microphones.DuplexAudio.arrival_time`: a real-time replay's own clock) to its
shape being ready.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from .config import LiveConfig
from .microphones import DuplexAudio

__all__ = ["LiveStats"]

logger = logging.getLogger("poe.hardware.live")
STAGES = ("audio", "features", "model", "output", "total")
CPU_STAGES = ("audio", "features", "keypoints", "arap", "contact", "output")


@dataclass
class LiveStats:
    """What a live run measured.

    Attributes
    ----------
    frames : int
        Shapes produced.
    dropped : int
        Windows skipped because the loop was behind.
    duration_s : float
        From the first to the last shape.
    latency_ms : dict
        Per stage (audio wait, features, model, output, total): mean and 95th percentile (ms).
    overflows : int
        Input overflows of the audio stream.
    mic_health : str
        The latest microphone health (:meth:`poe.audio.MicHealth.summary`), checked on the
        background and at every report.
    contact : str
        The latest contact estimate (with ``contact_run``), e.g. ``"contact p=0.91 at 80 mm, 45 deg,
        2.1 mm deep"``.
    """

    frames: int = 0
    dropped: int = 0
    duration_s: float = 0.0
    overflows: int = 0
    latency_ms: dict = field(default_factory=dict)
    mic_health: str = "not checked"
    contact: str = ""
    newest_to_mesh_ms: tuple = ()   # (p50, p95) ms from the arrival of a window's newest sample to its shape
    cpu_ms: dict = field(default_factory=dict)   # CPU time of the loop's thread per shape (ms), per stage

    @property
    def rate_hz(self) -> float:
        return (self.frames - 1) / self.duration_s if self.frames > 1 and self.duration_s > 0 else 0.0

    @property
    def cpu_per_frame_ms(self) -> float:
        """CPU time of the loop's thread per shape (ms): the sum of :attr:`cpu_ms`."""
        return float(sum(self.cpu_ms.values()))

    def summary(self) -> str:
        parts = [f"{self.frames} frames at {self.rate_hz:.1f} Hz ({self.dropped} windows dropped, "
                 f"{self.overflows} input overflows)"]
        for stage, (mean, p95) in self.latency_ms.items():
            parts.append(f"{stage} {mean:.1f}/{p95:.1f} ms")
        if self.newest_to_mesh_ms:
            parts.append("newest sample -> mesh p50 {:.1f} / p95 {:.1f} ms".format(*self.newest_to_mesh_ms))
        if self.cpu_ms:
            parts.append(f"CPU per shape {self.cpu_per_frame_ms:.2f} ms ("
                         + ", ".join(f"{k} {v:.2f}" for k, v in self.cpu_ms.items()) + ")")
        contact = f"; {self.contact}" if self.contact else ""
        return "; ".join(parts) + f" (mean/p95); microphones: {self.mic_health}{contact}"


def _latency(samples: dict[str, list[float]]) -> dict:
    return {k: (1000 * float(np.mean(v)), 1000 * float(np.percentile(v, 95))) for k, v in samples.items() if v}


def _background_health(proprioceptor) -> str:
    """One line on the background's microphones (logged as a warning when one is not ok)."""
    try:
        health = proprioceptor.health_monitor.background_health
    except ValueError as exc:  # a mic-subset model without this session's background
        return f"not checked ({exc})"
    if not health.ok:
        logger.warning("live: background microphones: %s", health.summary())
    return health.summary()


def _contact_line(contact) -> str:
    if not bool(contact.contact[0]):
        return f"no contact (p={contact.probability[0]:.2f})"
    force = "" if contact.force is None else f", {contact.force[0]:.2f} N"
    return (f"contact p={contact.probability[0]:.2f} at {contact.height[0]:.0f} mm, {contact.azimuth[0]:.0f} deg, "
            f"{contact.depth[0]:.1f} mm deep{force}")


def _keep_recent(recent, block, n: int):
    block = np.asarray(block)
    if block.ndim != 2 or block.shape[-1] == 0:
        return recent
    joined = block if recent is None else np.concatenate([recent, block], axis=-1)
    return joined[..., -n:]


def _clip_health(proprioceptor, recent, previous: str) -> str:
    """Health of the newest samples (warned about when not ok); the live loop keeps running either way."""
    if recent is None or recent.shape[-1] < proprioceptor.extractor.config.n_fft:
        return previous
    try:
        health = proprioceptor.mic_health(recent)
    except ValueError as exc:
        return f"not checked ({exc})"
    if not health.ok:
        logger.warning("live: microphones: %s (shapes keep coming%s)", health.summary(),
                       "; dead microphones are left out" if getattr(proprioceptor.model, "handles_dead_mics", False)
                       else "; this model was not trained to leave microphones out")
    return health.summary()


class _LiveLoop:
    """The state of one :func:`run_live` run: the shape stream, timings, stats and the newest samples.

    The per-frame path is kept lean: torch runs on one thread under ``inference_mode`` (set in
    :meth:`start`, restored in :meth:`finish`), the feature ring buffers are allocated once, the
    garbage collector's generations are frozen after the set-up (no collection of the model's
    objects in the loop), and nothing is logged per frame.
    """

    def __init__(self, config: LiveConfig, audio: DuplexAudio, sink, on_report) -> None:
        self.config, self.audio, self.sink, self.on_report = config, audio, sink, on_report
        self.stats = LiveStats()
        self.timings: dict[str, list[float]] = {s: [] for s in STAGES}
        self.cpu: dict[str, float] = {s: 0.0 for s in ("audio", "features", "contact", "output")}  # thread CPU s
        self.t_first = self.t_last = None
        self.recent = None  # the newest clip's worth of samples, for the microphone health in each report
        self.ages: list[float] = []  # s from the arrival of each window's newest sample to its shape
        self.kalman = None
        self._restore = None

    def start(self, model) -> None:
        """Record the background, build the Proprioceptor stream and the streaming features."""
        from ..audio import StreamingFeatureExtractor
        from ..models import Proprioceptor

        self.with_reference = bool(getattr(model.input, "needs_reference", False))
        if self.with_reference and not self.audio.has_reference:
            raise ValueError(f"audio.reference_channels: the model's features (kind={model.input.config.kind!r}) need "
                             "the speaker drive; name the interface's loopback inputs (ReSpeaker 6-mic: [6, 7])")
        background, background_reference = (self.audio.background(with_reference=True) if self.with_reference
                                            else (self.audio.background(), None))
        p = Proprioceptor(model, background, self.config.audio.sr, contact=self.config.contact_run,
                          background_reference=background_reference)
        if p.contact_needs_servo:
            raise ValueError(f"{self.config.contact_run}: the contact estimator also takes the servo encoder positions "
                             "(servo: append/residual), which poe-live does not read; train one with servo: none")
        if p.contact_estimator is not None and not p.contact_shares_features:
            raise ValueError(f"{self.config.contact_run}: the contact estimator uses other features than the shape "
                             "model (features.mics?); poe-live needs both on the same feature vector")
        self.shapes = p.stream(self.config.stream_max_iters)
        self.shapes.warm_up()  # the anchor meshes, before the first window is due
        self.stats.mic_health = _background_health(self.shapes.proprioceptor)
        self.features = StreamingFeatureExtractor(self.shapes.proprioceptor.extractor, self.config.hop_s,
                                                  reuse_frames=not self.config.exact_hop)
        logger.info("live: background recorded; windows of %d samples every %d samples (%.1f ms)",
                    self.features.window_samples, self.features.hop_samples, 1000 * self.features.hop_seconds)
        if self.config.temporal == "kalman" and p.predicts_meshes:
            from ..models.temporal import ConstantVelocityKalman

            self.kalman = ConstantVelocityKalman(3 * model.finger.n_keypoints, accel_std=self.config.kalman_accel_std,
                                                 meas_std=self.config.kalman_meas_std)
        self._restore = _lean_runtime()
        if self.config.prime:
            self._prime()
        # the loop starts at the newest sample: the set-up above never leaves a backlog of windows
        self.frame = self.frame0 = self.audio.frames_received
        self.t_report = time.monotonic()
        self.t_end = time.monotonic() + self.config.duration_s if self.config.duration_s > 0 else None

    def _prime(self) -> None:
        """Warm the shape stream on the newest window of audio (:meth:`ShapeStream.prime`)."""
        n = self.features.window_samples
        if self.with_reference:
            clip, reference, _ = self.audio.latest(n, with_reference=True)
        else:
            (clip, _), reference = self.audio.latest(n), None
        self.shapes.prime(self.shapes.proprioceptor.features(clip, reference))

    def step(self) -> bool:
        """Read the newest samples and turn the ready windows into shapes; False ends the run."""
        t0, c0 = time.monotonic(), time.thread_time()
        if self.t_end is not None and t0 >= self.t_end:
            return False
        timeout = max(2.0, 10 * self.config.hop_s)
        reference = None
        if self.with_reference:  # the speaker drive of the same samples, for the transfer / relative features
            block, reference, self.frame = self.audio.read_since(self.frame, timeout_s=timeout, with_reference=True)
        else:
            block, self.frame = self.audio.read_since(self.frame, timeout_s=timeout)
        self.recent = _keep_recent(self.recent, block, self.features.window_samples)
        t1, c1 = time.monotonic(), time.thread_time()
        features = self.features.push(block, reference=reference)
        t2, c2 = time.monotonic(), time.thread_time()
        self.cpu["audio"] += c1 - c0
        self.cpu["features"] += c2 - c1
        if not features:
            return True
        keep = features[-self.config.max_backlog:]
        self.stats.dropped += len(features) - len(keep)
        ends = self.features.latest_end - self.features.hop_samples * np.arange(len(keep) - 1, -1, -1)
        keep_going, t4 = True, t2
        for k, feature in enumerate(keep):
            t2 = time.monotonic() if k else t2
            shape, contact = self._shape(feature, int(ends[k]))
            t3, c3 = time.monotonic(), time.thread_time()
            arrived = self.audio.arrival_time(self.frame0 + int(ends[k]) - 1)
            if arrived is not None:
                self.ages.append(t3 - arrived)
            if contact is not None:
                self.stats.contact = _contact_line(contact)
            if self.sink is not None:
                keep_going = self.sink(shape, t3) if contact is None else self.sink(shape, t3, contact=contact)
            t4 = time.monotonic()
            self.cpu["output"] += time.thread_time() - c3
            for stage, dt in zip(STAGES, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t1)):
                if k == 0 or stage in ("model", "output"):
                    self.timings[stage].append(dt)
            self.stats.frames += 1
            self.t_first = t4 if self.t_first is None else self.t_first
            self.t_last = t4
            if keep_going is False:
                break
        if t4 - self.t_report >= self.config.report_every_s:
            self.report()
            self.t_report = t4
        return keep_going is not False

    def _shape(self, feature, end: int):
        """The shape of one window (ending at stream sample ``end``) and the contact estimate (or None);
        POE-M: key points (through the Kalman filter when asked), then the warm-started ARAP."""
        p = self.shapes.proprioceptor
        if self.kalman is None:
            shape = self.shapes.shape(feature)
        else:
            c0 = time.thread_time()
            kp = p.model.predict_keypoints(np.asarray(feature)[None])[0]
            kp = self.kalman.step(kp.ravel(), end / self.config.audio.sr).reshape(kp.shape)
            self.shapes.cpu_s["keypoints"] += time.thread_time() - c0
            shape = self.shapes.shape_from_keypoints(kp)
        c2 = time.thread_time()
        contact = p.contact_from_features(feature)
        self.cpu["contact"] += time.thread_time() - c2
        return shape, contact

    def _newest_to_mesh(self) -> tuple:
        return (1000 * float(np.median(self.ages)), 1000 * float(np.percentile(self.ages, 95))) if self.ages else ()

    def _cpu_ms(self) -> dict:
        n = max(1, self.stats.frames)
        cpu = {**self.cpu, **self.shapes.cpu_s}
        return {k: 1000 * cpu[k] / n for k in CPU_STAGES if cpu[k] > 0 or k in ("features", "keypoints", "arap")}

    def _update_stats(self) -> LiveStats:
        """The running numbers (duration, latencies, CPU per stage, overflows) into :attr:`stats`."""
        stats = self.stats
        if self.t_first is not None:
            stats.duration_s = self.t_last - self.t_first
        stats.latency_ms = _latency(self.timings)
        stats.newest_to_mesh_ms = self._newest_to_mesh()
        stats.cpu_ms = self._cpu_ms()
        stats.overflows = self.audio.input_overflows
        return stats

    def report(self) -> None:
        stats = self._update_stats()
        stats.mic_health = _clip_health(self.shapes.proprioceptor, self.recent, stats.mic_health)
        logger.info("live: %s", stats.summary())
        if self.on_report is not None:
            self.on_report(stats)

    def restore(self) -> None:
        """Undo :func:`_lean_runtime` (idempotent)."""
        if self._restore is not None:
            self._restore()
            self._restore = None

    def finish(self) -> LiveStats:
        self.restore()
        return self._update_stats()


def _lean_runtime():
    """One torch thread, inference mode, a 1 ms GIL switch interval (the audio thread gets the GIL
    within 1 ms instead of 5 ms) and a frozen garbage collector for the loop; returns the function
    that restores the previous settings."""
    import gc
    import sys

    import torch

    threads, interval = torch.get_num_threads(), sys.getswitchinterval()
    torch.set_num_threads(1)
    sys.setswitchinterval(0.001)
    inference = torch.inference_mode()
    inference.__enter__()
    gc.collect()
    gc.freeze()

    def restore() -> None:
        gc.unfreeze()
        inference.__exit__(None, None, None)
        sys.setswitchinterval(interval)
        torch.set_num_threads(threads)

    return restore
