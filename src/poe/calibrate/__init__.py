"""Calibrate the twin to a recording (``poe-calibrate``, docs/calibration.md).

Staged: the twin replays the recording's servo sequence; the mechanical parameters (modulus,
tendon offsets, play, channel friction) are fitted against its markers and clouds by bounded
least squares over FEM replays (:mod:`poe.calibrate.mechanics`); the acoustics then at the
calibrated shapes without FEM (:mod:`poe.calibrate.acoustic_fit`): per-microphone gain, ripple and
the speaker response in closed form, microphone heights, duct / wall loss, structure-borne level
and temperature by bounded least squares.
"""

from .config import AcousticFitConfig, CalibrateConfig, OptimiserConfig
from .parameters import PARAMETERS, Parameter, apply_parameters, parameter_values, resolve_parameters
from .run import calibrate

__all__ = ["calibrate", "CalibrateConfig", "OptimiserConfig", "AcousticFitConfig", "PARAMETERS", "Parameter",
           "resolve_parameters", "apply_parameters", "parameter_values"]
