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
from pathlib import Path
from typing import Callable

import numpy as np

from .config import LiveConfig
from .live_loop import LiveStats, _LiveLoop
from .microphones import DuplexAudio

__all__ = [
    "FrameWriter",
    "Open3DViewer",
    "LiveStats",
    "make_sink",
    "run_live",
]

logger = logging.getLogger(__name__)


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
        loop.restore()   # the torch / GIL / gc settings of the loop, also after an error
        if own_stream:
            audio.stop()
        if sink is not None and hasattr(sink, "close"):
            sink.close()
    return loop.finish()
