"""poe.sim: the physically grounded digital twin of POE that generates format-v1 datasets.

FEM (neo-Hookean P1 tets, tendons as constant-tension cables, servo play, probe contact), a 1-D
duct + wall + structure-path acoustic model of the six microphones, and a ray-cast structured-light
camera.  Entry points: :func:`simulate` and the ``poe-simulate`` command.

>>> from poe.config import load_config
>>> from poe.sim import SimConfig
>>> cfg = load_config(SimConfig, None, ["n_samples=10", "name=doc"])
>>> cfg.n_samples
10
"""

from .config import (AcousticsConfig, CameraConfig, ContactConfig, FemConfig, ServoConfig, SimConfig,
                     TrajectoryConfig)
from .generate import default_output_path, simulate

__all__ = ["AcousticsConfig", "CameraConfig", "ContactConfig", "FemConfig", "ServoConfig", "SimConfig",
           "TrajectoryConfig", "default_output_path", "simulate"]
