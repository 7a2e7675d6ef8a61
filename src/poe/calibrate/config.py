"""``poe-calibrate``'s config (configs/calibrate.yaml): which parameters, bounds, optimiser, acoustics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from ..config import OMIT_IF_DEFAULT
from ..validation import check_float, check_int

__all__ = ["CalibrateConfig", "OptimiserConfig", "AcousticFitConfig"]


def _default_parameters() -> list[str]:
    return ["fem.youngs_modulus", "servo.tendon_offsets", "servo.play", "servo.channel_friction"]


@dataclass
class OptimiserConfig:
    """``scipy.optimize.least_squares`` settings (docs/calibration.md, "Optimiser")."""

    max_nfev: int = 40             # residual evaluations at most; each iteration adds p replays for its Jacobian
    diff_step: float = 0.03        # finite-difference step, share of each parameter's bound range
    loss: Literal["linear", "soft_l1"] = "soft_l1"
    f_scale: float = 3.0           # residuals (in sigmas) beyond which soft_l1 turns linear
    xtol: float = 1e-2             # stop when a step moves the scaled parameters by < ~1 % of their ranges
    ftol: float = 1e-3             # or when the cost falls by < 0.1 % in a step
    marker_sigma: float = 0.5      # mm, scale of a marker coordinate's error
    cloud_sigma: float = 0.5       # mm, scale of a sample's cloud-to-surface distance

    def __post_init__(self) -> None:
        check_int("optimiser.max_nfev", self.max_nfev, minimum=1)
        for name in ("diff_step", "f_scale", "marker_sigma", "cloud_sigma", "xtol", "ftol"):
            check_float(f"optimiser.{name}", getattr(self, name), minimum=0.0)
        if self.loss not in ("linear", "soft_l1"):
            raise ValueError(f"optimiser.loss: expected 'linear' or 'soft_l1', got {self.loss!r}")


@dataclass
class AcousticFitConfig:
    """The closed-form device fit (per-mic gain and ripple)."""

    enabled: bool = True
    ripple: bool = True
    fmin: float = 200.0            # Hz: band of bins compared (the speaker's and the codec's pass band)
    fmax: float = 7000.0
    max_noise_excess_db: float = 0.5   # bins compared: where the twin's noise adds at most this (signal-dominated)
    noise_in_model: bool = True    # the twin's spectra include its noise floor (expected power), not the clean signal
    # the nonlinear acoustic parameters (mic heights, duct / wall loss, structure level, temperature):
    # scipy.optimize.least_squares at the simulated shapes, on at most nonlinear_samples compared samples
    nonlinear_samples: int | None = 40
    max_nfev: int = 30             # residual evaluations (renders of those samples); + p per Jacobian
    diff_step: float = 0.02        # finite-difference step, share of each bound range
    loss: Literal["linear", "soft_l1"] = "linear"
    f_scale: float = 3.0           # dB, where soft_l1 turns linear
    xtol: float = 1e-3
    ftol: float = 1e-4
    # a nonlinear parameter the data does not pin down (identifiability): "base" writes the base twin's
    # value into the calibrated config (and reports the estimate), "estimate" writes the estimate
    unidentified: Literal["base", "estimate"] = "base"

    def __post_init__(self) -> None:
        if self.unidentified not in ("base", "estimate"):
            raise ValueError(f"acoustics.unidentified: expected 'base' or 'estimate', got {self.unidentified!r}")
        if self.nonlinear_samples is not None:
            check_int("acoustics.nonlinear_samples", self.nonlinear_samples, minimum=1)
        check_int("acoustics.max_nfev", self.max_nfev, minimum=1)
        for name in ("diff_step", "f_scale", "xtol", "ftol"):
            check_float(f"acoustics.{name}", getattr(self, name), minimum=0.0)
        if self.loss not in ("linear", "soft_l1"):
            raise ValueError(f"acoustics.loss: expected 'linear' or 'soft_l1', got {self.loss!r}")
        check_float("acoustics.fmin", self.fmin, minimum=0.0, strict=False)
        if not self.fmax > self.fmin:
            raise ValueError(f"acoustics.fmax: expected > fmin = {self.fmin}, got {self.fmax}")


@dataclass
class CalibrateConfig:
    """What ``poe-calibrate`` fits and how.

    Attributes
    ----------
    base : str
        SimConfig YAML of the twin to start from (its values are the starting point; its name and
        seed name the calibrated twin's). Never the stand-in's own config.
    parameters : list of str
        Parameters to fit (:data:`poe.calibrate.parameters.PARAMETERS`): mechanical ones (FEM) and
        acoustic ones (no FEM; per-mic gain and ripple are fitted whenever ``acoustics.enabled``).
    bounds : dict
        ``{name: [lo, hi]}`` replacing a parameter's default bounds (checked against its physical range).
    max_samples : int or None
        Compare at most this many contact-free samples (whole trajectories, from the start).
    outlier_sigma : float
        A compared sample whose marker RMS after the fit exceeds the median by this many robust
        sds (1.4826 MAD) is flagged as an outlier and reported.
    bootstrap : int
        Resamples of trajectories for ``intervals: bootstrap``.
    intervals : str
        How the mechanical parameters' 95 % intervals are computed
        (:func:`poe.calibrate.mechanics.scaled_intervals`): ``cluster`` (cluster-robust sandwich over
        trajectories with t(G-1) quantiles), ``fisher`` (the textbook least-squares interval),
        ``wider`` (default: per parameter the wider of the two; docs/calibration.md measures the
        coverage of each on the twin)
        or ``bootstrap`` (the linearised bootstrap).
    replay_tolerance : float
        Factor on the FEM's force and length tolerances in the calibration's replays (1.0: the twin's;
        0.1: ~10x closer to the equilibrium for ~5-8 % more Newton iterations, docs/calibration.md).
    replay_droop_iterations : int
        0 (default): the replays' droop compensation uses the previous sample's load; n > 0: the
        sample's own, by n fixed-point iterations (n + 1 solves per sample; removes most of the
        replay's systematic error, :func:`poe.calibrate.replay.replay_trajectory`).
    workers, backend : FEM replays in parallel (:func:`poe.parallel.run_jobs`).
    name : str
        Name of the calibrated SimConfig.
    repeatability : str or None
        Repeatability recording (:mod:`poe.sim.repeatability`): the noise model (self, room, whine
        levels) and the feature signal-to-noise; None leaves the base twin's noise levels.
    """

    base: str = "configs/sim/default.yaml"
    parameters: list[str] = field(default_factory=_default_parameters)
    bounds: dict = field(default_factory=dict)
    max_samples: int | None = None
    outlier_sigma: float = 5.0
    bootstrap: int = 200
    # factor on the FEM's force / length tolerances in the replays only (the calibrated twin keeps its own);
    # left out of the config's dict and hash at its default, as intervals
    replay_tolerance: float = field(default=1.0, metadata={OMIT_IF_DEFAULT: True})
    replay_droop_iterations: int = field(default=0, metadata={OMIT_IF_DEFAULT: True})
    # left out of the config's dict and hash at its default: a calibration cached by its config hash stays valid
    intervals: Literal["cluster", "fisher", "wider", "bootstrap"] = field(default="wider", metadata={OMIT_IF_DEFAULT: True})
    seed: int = 0
    workers: int = 1
    backend: Literal["process", "ray"] = "process"
    name: str = "calibrated"
    repeatability: str | None = None   # a repeatability recording (poe-simulate --protocol repeatability) for the noise model
    optimiser: OptimiserConfig = field(default_factory=OptimiserConfig)
    acoustics: AcousticFitConfig = field(default_factory=AcousticFitConfig)

    def __post_init__(self) -> None:
        if self.max_samples is not None:
            check_int("max_samples", self.max_samples, minimum=1)
        check_float("outlier_sigma", self.outlier_sigma, minimum=0.0)
        check_int("bootstrap", self.bootstrap, minimum=0)
        check_float("replay_tolerance", self.replay_tolerance, minimum=0.0)
        check_int("replay_droop_iterations", self.replay_droop_iterations, minimum=0)
        if self.intervals not in ("cluster", "fisher", "wider", "bootstrap"):
            raise ValueError(f"intervals: expected 'cluster', 'fisher', 'wider' or 'bootstrap', got {self.intervals!r}")
        check_int("workers", self.workers, minimum=1)
        if self.backend not in ("process", "ray"):
            raise ValueError(f"backend: expected 'process' or 'ray', got {self.backend!r}")
        from .parameters import resolve_parameters

        params = resolve_parameters(self.parameters, self.bounds)   # raises on unknown names and bad bounds
        acoustic = [p.name for p in params if p.stage == "acoustics"]
        if acoustic and not self.acoustics.enabled:
            raise ValueError(f"parameters {acoustic} need the acoustic stage, but acoustics.enabled is false")
