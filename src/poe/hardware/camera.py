"""Cameras that hand over coloured point clouds.

Structured-light camera SDKs (the paper used a Zivid One+) are not on PyPI, so
poe talks to a camera through a small interface: ``capture()`` returns a cloud
(an ``open3d.geometry.PointCloud``, ``(points, colors)`` arrays or the path of a
PLY/PCD file) for the finger's current pose.

- :class:`DirectoryCamera`: the camera software exports each capture into a
  folder; a capture optionally triggers it (a shell command or a Python callable)
  and waits for the next new, completely written file.
- :class:`CallableCamera`: any function returning a cloud (e.g. an SDK wrapper).
- :class:`SyntheticCamera`: renders the finger model bent according to the servo
  positions (:mod:`poe.hardware.synthetic`), for dry runs against the emulator.
"""

from __future__ import annotations

import logging
import subprocess
import time
from pathlib import Path
from typing import Callable, Protocol

from .config import RGBDCameraConfig

__all__ = ["Camera", "CameraError", "DirectoryCamera", "CallableCamera", "SyntheticCamera"]

logger = logging.getLogger(__name__)


class CameraError(RuntimeError):
    """No cloud arrived in time, or the trigger failed."""


class Camera(Protocol):
    def capture(self):
        """Return the cloud of the current pose."""


class DirectoryCamera:
    """Wait for the camera software's next export in ``config.directory``.

    A file counts as new when it was not there (or had another modification time)
    at the previous capture, and as complete when its size stops changing.

    Parameters
    ----------
    config : RGBDCameraConfig
    trigger : callable, optional
        Called (no arguments) to request a capture; overrides ``config.trigger_command``.
    """

    def __init__(self, config: RGBDCameraConfig, trigger: Callable[[], None] | None = None) -> None:
        self.config = config
        self.directory = Path(config.directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self._trigger = trigger
        self._seen = self._files()

    def _files(self) -> dict[Path, int]:
        """Cloud files in the folder and their modification times (ns)."""
        found: dict[Path, int] = {}
        for pattern in self.config.patterns:
            for path in self.directory.glob(pattern):
                try:
                    found[path] = path.stat().st_mtime_ns
                except FileNotFoundError:  # removed meanwhile
                    pass
        return found

    def _request(self) -> None:
        if self._trigger is not None:
            self._trigger()
        elif self.config.trigger_command:
            result = subprocess.run(self.config.trigger_command, shell=True, capture_output=True, text=True,
                                    timeout=self.config.timeout_s)
            if result.returncode != 0:
                raise CameraError(f"camera trigger {self.config.trigger_command!r} failed "
                                  f"(exit {result.returncode}): {result.stderr.strip()[-500:]}")

    def _stable(self, path: Path) -> bool:
        """Whether ``path``'s size stays the same over ``settle_s`` (the export is complete)."""
        try:
            size = path.stat().st_size
            time.sleep(self.config.settle_s)
            return size > 0 and path.stat().st_size == size
        except FileNotFoundError:
            return False

    def capture(self) -> Path:
        """Trigger (if configured) and return the path of the next new cloud file.

        Raises
        ------
        CameraError
            If no new file is complete within ``timeout_s``.
        """
        self._request()
        deadline = time.monotonic() + self.config.timeout_s
        while True:
            files = self._files()
            new = [p for p, mtime in files.items() if self._seen.get(p) != mtime]
            if new:
                newest = max(new, key=lambda p: (files[p], p.name))
                if self._stable(newest):
                    self._seen.update(self._files())
                    if len(new) > 1:
                        logger.warning("%d new clouds appeared at once; using the newest, %s", len(new), newest.name)
                    return newest
            if time.monotonic() > deadline:
                raise CameraError(
                    f"no new point cloud ({', '.join(self.config.patterns)}) appeared in {self.directory} "
                    f"within {self.config.timeout_s} s"
                )
            time.sleep(self.config.poll_s)


class CallableCamera:
    """Wrap ``grab()``, a function that returns a cloud, as a camera."""

    def __init__(self, grab: Callable[[], object]) -> None:
        self._grab = grab

    def capture(self):
        return self._grab()


class SyntheticCamera:
    """Render the finger bent by the current servo positions (dry runs).

    Parameters
    ----------
    finger : poe.finger.Finger
    positions : callable
        Returns the present servo positions (2,), e.g. ``bus.read_positions``.
    base_from_camera : (4, 4) float, optional
        Pose of the virtual camera (the calibration a real setup would measure).
    view_dir : (3,) float, optional
        Viewing direction (default: from the markers' side, slightly from above).
    """

    def __init__(self, finger, positions: Callable[[], object], base_from_camera=None,
                 view_dir=None, density: float = 2.0) -> None:
        from .synthetic import toward_markers

        self.finger = finger
        self.positions = positions
        self.base_from_camera = base_from_camera
        self.view_dir = toward_markers(finger) if view_dir is None else view_dir
        self.density = density
        self._count = 0

    def capture(self):
        from .synthetic import bend, pose_from_servos, render_cloud

        angle, direction = pose_from_servos(self.positions())
        vertices = bend(self.finger.vertices, angle, direction, self.finger.config.length)
        self._count += 1
        return render_cloud(self.finger, vertices, view_dir=self.view_dir, density=self.density,
                            base_from_camera=self.base_from_camera, noise=0.05, seed=self._count)
