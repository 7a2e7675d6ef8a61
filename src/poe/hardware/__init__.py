"""The real POE: servos, microphone array and speaker, camera point clouds, collection and live use.

- :mod:`~poe.hardware.servos`: :class:`ServoBus`, two XC330-M288-T on Protocol 2.0 (dynamixel-sdk);
  :mod:`~poe.hardware.control_table`, :mod:`~poe.hardware.protocol`.
- :mod:`~poe.hardware.emulator`: :class:`ServoEmulator`, a Protocol 2.0 bus on a pseudo-terminal
  (``python -m poe.hardware.emulator`` for dry runs).
- :mod:`~poe.hardware.microphones`: :class:`DuplexAudio`, speaker excitation + six microphones
  through one PortAudio duplex stream (sounddevice).
- :mod:`~poe.hardware.pointclouds`: :class:`CloudProcessor`, calibration, HSV segmentation and the
  seven red markers; :mod:`~poe.hardware.camera`: directory-watching and other cameras.
- :mod:`~poe.hardware.collect`: :func:`collect` (``poe-collect``);
  :mod:`~poe.hardware.live`: :func:`run_live` (``poe-live``).

Nothing optional (dynamixel-sdk, sounddevice, open3d) is imported before it is used.

Configs: :class:`ServoBusConfig`, :class:`AudioConfig`, :class:`RGBDCameraConfig`,
:class:`PointCloudConfig`, :class:`CollectTrajectoryConfig`, :class:`CollectConfig`,
:class:`LiveConfig`.  ``ServoConfig``, ``TrajectoryConfig`` and ``CameraConfig`` are the deprecated
names of the first ones (they clashed with ``poe.sim``'s classes of the same names).
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "ServoBus": "servos",
    "ServoError": "servos",
    "ServoLimitError": "servos",
    "ServoEmulator": "emulator",
    "DuplexAudio": "microphones",
    "ReplayStream": "microphones",
    "make_excitation": "microphones",
    "CloudProcessor": "pointclouds",
    "FingerObservation": "pointclouds",
    "load_calibration": "pointclouds",
    "read_cloud": "pointclouds",
    "DirectoryCamera": "camera",
    "CallableCamera": "camera",
    "SyntheticCamera": "camera",
    "collect": "collect",
    "plan_trajectory": "collect",
    "run_live": "live",
    "TorqueOff": "servos",
    "ServoBusConfig": "config",
    "AudioConfig": "config",
    "PointCloudConfig": "config",
    "RGBDCameraConfig": "config",
    "CollectTrajectoryConfig": "config",
    "CollectConfig": "config",
    "LiveConfig": "config",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    # renamed classes (poe.sim has classes of the same names): config.DEPRECATED_NAMES
    from ..config import renamed_attribute
    from . import config

    return renamed_attribute(__name__, name, config.DEPRECATED_NAMES, lambda new: getattr(config, new),
                             "{module}.{name} is deprecated (poe.sim has its own {name}); use {module}.{new}")
