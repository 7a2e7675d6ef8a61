"""poe.sim: the physically grounded digital twin of POE that generates format-v1 datasets.

FEM (neo-Hookean P1 tets, nylon tendons as cables with derived series stiffness, slack/pretension
and capstan-like routing friction), robot-arm contact episodes, a 1-D duct + wall + structure-path
acoustic model of the six microphones, and a ray-cast structured-light camera with HSV
segmentation errors.  Entry points: :func:`simulate` and the ``poe-simulate`` command.

>>> from poe.config import load_config
>>> from poe.sim import SimConfig
>>> cfg = load_config(SimConfig, None, ["n_samples=10", "name=doc"])
>>> cfg.n_samples
10
"""

import warnings

from .config import (AcousticsConfig, FemConfig, SimConfig, TwinCameraConfig, TwinContactConfig, TwinServoConfig,
                     TwinTrajectoryConfig)
from .generate import default_output_path, simulate

__all__ = ["AcousticsConfig", "FemConfig", "SimConfig", "TwinCameraConfig", "TwinContactConfig", "TwinServoConfig",
           "TwinTrajectoryConfig", "default_output_path", "simulate"]

_DEPRECATED = {"ServoConfig": TwinServoConfig, "TrajectoryConfig": TwinTrajectoryConfig,
               "CameraConfig": TwinCameraConfig, "ContactConfig": TwinContactConfig}


def __getattr__(name: str):
    if name in _DEPRECATED:
        new = _DEPRECATED[name]
        warnings.warn(f"poe.sim.{name} is deprecated; use poe.sim.{new.__name__} (the twin's class, not the "
                      f"hardware's)", DeprecationWarning, stacklevel=2)
        return new
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
