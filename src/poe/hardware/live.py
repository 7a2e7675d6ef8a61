"""``poe-live``: background, then audio -> features -> model -> mesh, continuously.

The loop reads the newest microphone samples from a :class:`DuplexAudio`, records the start-up
background, builds a :class:`poe.models.Proprioceptor` of the fitted acoustic model with it, and
runs one :class:`poe.models.ShapeStream` (POE-M: each frame warm-started from the previous mesh):
samples go into a :class:`poe.audio.StreamingFeatureExtractor` (overlapping 0.25 s windows every
``hop_s``), the windows that are ready (at most ``max_backlog`` of them, newest last; older ones are
counted as dropped, never queued up) become shapes, and each shape goes to a sink: an open3d
window, a folder of frames, or nothing. Latency per stage is measured and reported.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .config import LiveConfig
from .microphones import DuplexAudio

__all__ = [
    "FrameWriter",
    "Open3DViewer",
    "LiveStats",
    "make_sink",
    "run_live",
]

logger = logging.getLogger(__name__)
STAGES = ("audio", "features", "model", "output", "total")


class FrameWriter:
    """Write every ``every``-th frame to ``directory`` as ``frame_000123.npz`` (vertices, faces, t, and
    with a contact estimator ``contact_probability``, ``contact_location`` (3,) mm, ``contact_depth``,
    ``contact_force``) or ``.ply``."""

    def __init__(self, directory, faces=None, every: int = 1, fmt: str = "npz") -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.faces, self.every, self.fmt = faces, every, fmt
        self.count = 0
        self.written = 0

    def __call__(self, vertices: np.ndarray, t: float, contact=None) -> bool:
        k, self.count = self.count, self.count + 1
        if k % self.every:
            return True
        path = self.directory / f"frame_{k:06d}.{self.fmt}"
        if self.fmt == "npz":
            arrays = {"vertices": np.asarray(vertices, np.float32), "t": np.float64(t)}
            if self.faces is not None:
                arrays["faces"] = np.asarray(self.faces, np.int32)
            if contact is not None:
                arrays.update(contact_probability=np.float64(contact.probability[0]),
                              contact_location=np.asarray(contact.location[0], np.float32),
                              contact_depth=np.float64(contact.depth[0]),
                              contact_force=np.float64(np.nan if contact.force is None else contact.force[0]))
            np.savez(path, **arrays)
        else:
            import trimesh

            if self.faces is not None:
                trimesh.Trimesh(vertices, self.faces, process=False).export(path)
            else:
                trimesh.PointCloud(vertices).export(path)
        self.written += 1
        return True

    def close(self) -> None:
        pass


class Open3DViewer:
    """Show the shape in an open3d window; returns False from a call once the window is closed."""

    def __init__(self, faces=None, title: str = "poe-live") -> None:
        from .._optional import require_package

        o3d = require_package("open3d", extra="hardware", purpose="showing the live mesh")
        self._o3d = o3d
        self.faces = faces
        self._vis = o3d.visualization.Visualizer()
        if not self._vis.create_window(window_name=title, width=800, height=800):
            raise RuntimeError("open3d could not open a window (no display?)")
        self._geom = None

    def __call__(self, vertices: np.ndarray, t: float, contact=None) -> bool:
        o3d = self._o3d
        if contact is not None:
            self._show_contact(contact)
        vec = o3d.utility.Vector3dVector(np.asarray(vertices, np.float64))
        if self._geom is None:
            if self.faces is not None:
                self._geom = o3d.geometry.TriangleMesh(vec, o3d.utility.Vector3iVector(np.asarray(self.faces, np.int32)))
                self._geom.compute_vertex_normals()
            else:
                self._geom = o3d.geometry.PointCloud(vec)
            self._vis.add_geometry(self._geom)
        else:
            if self.faces is not None:
                self._geom.vertices = vec
                self._geom.compute_vertex_normals()
            else:
                self._geom.points = vec
            self._vis.update_geometry(self._geom)
        alive = self._vis.poll_events()
        self._vis.update_renderer()
        return bool(alive)

    def _show_contact(self, contact) -> None:
        """A red sphere at the estimated contact point while contact is detected (hidden otherwise)."""
        o3d = self._o3d
        if getattr(self, "_marker", None) is None:
            self._marker = o3d.geometry.TriangleMesh.create_sphere(radius=3.0)
            self._marker.paint_uniform_color([0.9, 0.1, 0.1])
            self._marker_at = np.zeros(3)
            self._vis.add_geometry(self._marker, reset_bounding_box=False)
        target = np.asarray(contact.location[0], np.float64) if bool(contact.contact[0]) else np.array([0, 0, -1e4])
        self._marker.translate(target - self._marker_at)
        self._marker_at = target
        self._vis.update_geometry(self._marker)

    def close(self) -> None:
        self._vis.destroy_window()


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

    @property
    def rate_hz(self) -> float:
        return (self.frames - 1) / self.duration_s if self.frames > 1 and self.duration_s > 0 else 0.0

    def summary(self) -> str:
        parts = [f"{self.frames} frames at {self.rate_hz:.1f} Hz ({self.dropped} windows dropped, "
                 f"{self.overflows} input overflows)"]
        for stage, (mean, p95) in self.latency_ms.items():
            parts.append(f"{stage} {mean:.1f}/{p95:.1f} ms")
        if self.newest_to_mesh_ms:
            parts.append("newest sample -> mesh p50 {:.1f} / p95 {:.1f} ms".format(*self.newest_to_mesh_ms))
        contact = f"; {self.contact}" if self.contact else ""
        return "; ".join(parts) + f" (mean/p95); microphones: {self.mic_health}{contact}"


def _latency(samples: dict[str, list[float]]) -> dict:
    return {k: (1000 * float(np.mean(v)), 1000 * float(np.percentile(v, 95))) for k, v in samples.items() if v}


def make_sink(config: LiveConfig, faces):
    """The sink ``config.display`` asks for: an open3d window, a FrameWriter, or None.

    ``display="auto"`` without a display and without ``output`` shows and saves nothing: that is
    allowed (the log still reports rates and latencies) but warned about.
    """
    want = config.display
    if want == "auto":
        want = "window" if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") else "headless"
        if want == "headless" and config.output is None:
            logger.warning("poe-live: no display (DISPLAY/WAYLAND_DISPLAY unset) and no output folder: shapes are "
                           "neither shown nor saved; set output=<folder> to save frames")
    if want == "window":
        try:
            return Open3DViewer(faces)
        except Exception as exc:
            if config.display == "window":
                raise
            logger.warning("no open3d window (%s); running headless", exc)
    if config.output is not None:
        return FrameWriter(config.output, faces, config.save_every, config.save_format)
    return None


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


def run_live(config: LiveConfig, model, *, audio: DuplexAudio | None = None, sink=None,
             stop: threading.Event | None = None, on_report: Callable[[LiveStats], None] | None = None) -> LiveStats:
    """Run the live loop until ``config.duration_s`` (0: forever), ``stop`` is set, or Ctrl-C.

    Parameters
    ----------
    config : LiveConfig
    model : poe.models.ShapeModel
        A fitted acoustic model (:func:`poe.models.load`); POE-M gives meshes, the others clouds.
    audio : DuplexAudio, optional
        Default: a duplex stream on ``config.audio``. Started here if not running.
    sink : callable, optional
        ``sink(vertices, t) -> bool`` (False stops); default from :func:`make_sink`.
    on_report : callable, optional
        Called with the running stats every ``report_every_s``.

    Returns
    -------
    LiveStats
    """
    from ..models import MeshModel

    audio = DuplexAudio(config.audio) if audio is None else audio
    faces = np.asarray(model.faces) if isinstance(model, MeshModel) else None
    sink = make_sink(config, faces) if sink is None else sink
    loop = _LiveLoop(config, audio, sink, on_report)
    own_stream = not audio.running
    if own_stream:
        audio.start()
    try:
        loop.start(model)
        while (stop is None or not stop.is_set()) and loop.step():
            pass
    except KeyboardInterrupt:
        logger.info("live: interrupted")
    finally:
        if own_stream:
            audio.stop()
        if sink is not None and hasattr(sink, "close"):
            sink.close()
    return loop.finish()


class _LiveLoop:
    """The state of one :func:`run_live` run: the shape stream, timings, stats and the newest samples."""

    def __init__(self, config: LiveConfig, audio: DuplexAudio, sink, on_report) -> None:
        self.config, self.audio, self.sink, self.on_report = config, audio, sink, on_report
        self.stats = LiveStats()
        self.timings: dict[str, list[float]] = {s: [] for s in STAGES}
        self.t_first = self.t_last = None
        self.recent = None  # the newest clip's worth of samples, for the microphone health in each report
        self.ages: list[float] = []  # s from the arrival of each window's newest sample to its shape
        self.kalman = None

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
        self.shapes = p.stream()
        self.shapes.warm_up()  # the anchor meshes, before the first window is due
        self.stats.mic_health = _background_health(self.shapes.proprioceptor)
        self.features = StreamingFeatureExtractor(self.shapes.proprioceptor.extractor, self.config.hop_s)
        logger.info("live: background recorded; windows of %d samples every %d samples (%.1f ms)",
                    self.features.window_samples, self.features.hop_samples, 1000 * self.features.hop_seconds)
        self.frame = self.frame0 = self.audio.frames_received
        if self.config.temporal == "kalman" and p.predicts_meshes:
            from ..models.temporal import ConstantVelocityKalman

            self.kalman = ConstantVelocityKalman(3 * model.finger.n_keypoints, accel_std=self.config.kalman_accel_std,
                                                 meas_std=self.config.kalman_meas_std)
        self.t_report = time.monotonic()
        self.t_end = time.monotonic() + self.config.duration_s if self.config.duration_s > 0 else None

    def step(self) -> bool:
        """Read the newest samples and turn the ready windows into shapes; False ends the run."""
        t0 = time.monotonic()
        if self.t_end is not None and t0 >= self.t_end:
            return False
        timeout = max(2.0, 10 * self.config.hop_s)
        reference = None
        if self.with_reference:  # the speaker drive of the same samples, for the transfer / relative features
            block, reference, self.frame = self.audio.read_since(self.frame, timeout_s=timeout, with_reference=True)
        else:
            block, self.frame = self.audio.read_since(self.frame, timeout_s=timeout)
        self.recent = _keep_recent(self.recent, block, self.features.window_samples)
        t1 = time.monotonic()
        features = self.features.push(block, reference=reference)
        t2 = time.monotonic()
        if not features:
            return True
        keep = features[-self.config.max_backlog:]
        self.stats.dropped += len(features) - len(keep)
        keep_going, t4 = True, t2
        ends = self.features.latest_end - self.features.hop_samples * np.arange(len(features) - 1, -1, -1)
        ends = ends[len(features) - len(keep):]
        for k, feature in enumerate(keep):
            t2 = time.monotonic() if k else t2
            shape = self._shape(feature, int(ends[k]))
            contact = self.shapes.proprioceptor.contact_from_features(feature)
            t3 = time.monotonic()
            if contact is not None:
                self.stats.contact = _contact_line(contact)
            if self.sink is None:
                keep_going = True
            else:
                keep_going = self.sink(shape, t3) if contact is None else self.sink(shape, t3, contact=contact)
            t4 = time.monotonic()
            for stage, dt in zip(STAGES, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t1)):
                if k == 0 or stage in ("model", "output"):
                    self.timings[stage].append(dt)
            arrived = self.audio.arrival_time(self.frame0 + int(ends[k]) - 1)
            if arrived is not None:
                self.ages.append(t3 - arrived)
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
        """The shape of one window (ending at stream sample ``end``), through the Kalman filter when asked."""
        if self.kalman is None:
            return self.shapes.shape(feature)
        model = self.shapes.proprioceptor.model
        kp = model.predict_keypoints(np.asarray(feature)[None])[0]
        t = end / self.config.audio.sr
        kp = self.kalman.step(kp.ravel(), t).reshape(kp.shape)
        return self.shapes.shape_from_keypoints(kp)

    def _newest_to_mesh(self) -> tuple:
        return (1000 * float(np.median(self.ages)), 1000 * float(np.percentile(self.ages, 95))) if self.ages else ()

    def report(self) -> None:
        stats = self.stats
        stats.duration_s, stats.latency_ms = self.t_last - self.t_first, _latency(self.timings)
        stats.newest_to_mesh_ms = self._newest_to_mesh()
        stats.overflows = self.audio.input_overflows
        stats.mic_health = _clip_health(self.shapes.proprioceptor, self.recent, stats.mic_health)
        logger.info("live: %s", stats.summary())
        if self.on_report is not None:
            self.on_report(stats)

    def finish(self) -> LiveStats:
        if self.t_first is not None:
            self.stats.duration_s = self.t_last - self.t_first
        self.stats.latency_ms = _latency(self.timings)
        self.stats.newest_to_mesh_ms = self._newest_to_mesh()
        self.stats.overflows = self.audio.input_overflows
        return self.stats
