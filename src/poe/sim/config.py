"""Typed configuration of the POE digital twin (all lengths mm, forces N, stresses MPa)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from ..finger import FingerConfig

__all__ = ["FemConfig", "ServoConfig", "ContactConfig", "TrajectoryConfig", "AcousticsConfig",
           "CameraConfig", "SimConfig"]


def _check_positive(obj, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not value > 0:
            raise ValueError(f"{type(obj).__name__}.{name} must be > 0, got {value}")


def _check_range(obj, name: str) -> None:
    lo, hi = getattr(obj, name)
    if not lo <= hi:
        raise ValueError(f"{type(obj).__name__}.{name}: expected (low, high) with low <= high, got {(lo, hi)}")


@dataclass
class FemConfig:
    """Quasi-static neo-Hookean FEM on a coarse P1 tet mesh (Dragon Skin 20)."""

    youngs_modulus: float = 0.5        # MPa
    poisson_ratio: float = 0.45
    # Coarse P1 tets lock in bending: at 6 mm they deflect 25% less under a tip force than P2 tets
    # on the same mesh (felupe, docs/sim.md).  The solver uses youngs_modulus * stiffness_correction.
    stiffness_correction: float = 0.75
    edge_length: float = 6.0           # tet edge (mm): ~480 nodes, like the authors' 548-node SOFA scene
    anchor_radius: float = 4.0         # tendon anchor load spread over nodes within this radius (mm)
    tol_force: float = 2e-3            # N
    tol_length: float = 2e-3           # mm
    max_iter: int = 30

    def __post_init__(self) -> None:
        _check_positive(self, "youngs_modulus", "stiffness_correction", "edge_length", "anchor_radius", "tol_force",
                        "tol_length", "max_iter")
        if not 0 <= self.poisson_ratio < 0.5:
            raise ValueError(f"FemConfig.poisson_ratio must be in [0, 0.5), got {self.poisson_ratio}")


@dataclass
class ServoConfig:
    """Two XC330 servos with pulleys; routing friction as a play (backlash) operator."""

    ticks_per_rev: int = 4096
    center_tick: int = 2048
    pulley_radius: float = 8.0         # mm
    max_angle_deg: float = 170.0       # largest servo rotation from the centre in trajectories
    play: float = 0.8                  # mm, half width of the direction-dependent dead band
    tendon_stiffness: float = 40.0     # N/mm, series stretch of the nylon tendon and routing
    servo_compliance: float = 1.5      # encoder ticks lost per N of tendon tension (P-controller droop)
    encoder_noise: float = 1.0         # ticks (std)

    def __post_init__(self) -> None:
        _check_positive(self, "ticks_per_rev", "pulley_radius", "max_angle_deg", "tendon_stiffness")
        for name in ("play", "servo_compliance", "encoder_noise"):
            if getattr(self, name) < 0:
                raise ValueError(f"ServoConfig.{name} must be >= 0, got {getattr(self, name)}")


@dataclass
class ContactConfig:
    """A rigid spherical probe (robot arm) pushing the finger in contact episodes."""

    episode_probability: float = 0.45  # chance that a hold between waypoints becomes a contact episode
    radius: float = 6.0                # mm
    depth: tuple[float, float] = (2.0, 9.0)      # indentation range past first touch (mm)
    height: tuple[float, float] = (25.0, 105.0)  # contact heights on the rest finger (mm)
    steps: int = 3                     # samples per contact episode (the probe pushes in)
    stiffness: float = 5.0             # penalty stiffness per surface vertex, N/mm

    def __post_init__(self) -> None:
        if not 0 <= self.episode_probability <= 1:
            raise ValueError(f"ContactConfig.episode_probability must be in [0, 1], got {self.episode_probability}")
        _check_positive(self, "radius", "steps", "stiffness")
        _check_range(self, "depth")
        _check_range(self, "height")


@dataclass
class TrajectoryConfig:
    """Servo waypoints over the workspace, sampled as a real collection would."""

    samples_per_trajectory: int = 25
    steps_per_move: tuple[int, int] = (2, 5)  # samples while moving between waypoints
    dt: float = 0.5                    # s between samples
    rest_start: bool = True            # every trajectory starts at rest (fresh play state)

    def __post_init__(self) -> None:
        _check_positive(self, "samples_per_trajectory", "dt")
        _check_range(self, "steps_per_move")
        if self.steps_per_move[0] < 1:
            raise ValueError(f"TrajectoryConfig.steps_per_move must be >= 1, got {self.steps_per_move}")


@dataclass
class AcousticsConfig:
    """Speaker -> cavity duct / wall / structure path -> six microphones, plus nuisances."""

    sr: int = 16000
    clip_seconds: float = 0.25
    background_seconds: float = 1.0
    excitation: Literal["white", "chirp"] = "white"
    chirp_band: tuple[float, float] = (100.0, 7900.0)
    temperature: float = 22.0          # deg C at the start
    temperature_drift: float = 0.02    # deg C random-walk std per sample
    duct_loss: float = 1.0             # multiplies the visco-thermal boundary-layer attenuation
    radiation_end: Literal["closed", "open"] = "closed"
    wall_loss: float = 0.08            # 1/mm: transmission loss per mm of wall at 1 kHz (scaled ~sqrt(f))
    structure_speed: float = 1000.0    # m/s, silicone
    structure_level: float = 0.25      # structure-borne path amplitude relative to the duct path
    structure_loss: float = 0.004      # 1/(mm kHz): attenuation of the structure path
    contact_damping: float = 0.6       # max extra damping at a mic under the probe (fraction)
    contact_width: float = 12.0        # mm, reach of the probe's damping along the surface
    gain_scatter_db: float = 1.5       # per-mic gain spread (std, dB)
    response_scatter_db: float = 1.0   # per-mic smooth frequency-response ripple (std, dB)
    self_noise: float = 0.002          # mic self-noise (std, relative to full scale)
    room_noise: float = 0.003          # room background (pink-ish, std relative to full scale)
    servo_noise: float = 0.002         # servo whine harmonics amplitude per N of tension
    servo_fundamental: float = 930.0   # Hz
    level: float = 0.05                # speaker level (full scale = 1.0 after the transfer)
    dtype: Literal["int16", "float32"] = "int16"

    def __post_init__(self) -> None:
        _check_positive(self, "sr", "clip_seconds", "background_seconds", "structure_speed", "level")
        if self.sr < 16000:
            raise ValueError(f"AcousticsConfig.sr must be >= 16000 Hz, got {self.sr}")
        _check_range(self, "chirp_band")
        for name in ("duct_loss", "wall_loss", "structure_level", "structure_loss", "contact_damping",
                     "gain_scatter_db", "response_scatter_db", "self_noise", "room_noise", "servo_noise",
                     "temperature_drift"):
            if getattr(self, name) < 0:
                raise ValueError(f"AcousticsConfig.{name} must be >= 0, got {getattr(self, name)}")

    @property
    def n_clip(self) -> int:
        return int(round(self.sr * self.clip_seconds))

    @property
    def n_background(self) -> int:
        return int(round(self.sr * self.background_seconds))


@dataclass
class CameraConfig:
    """A fixed virtual structured-light camera (pinhole, ray cast) and the red-marker segmentation."""

    position: tuple[float, float, float] = (-230.0, -330.0, 90.0)  # mm, base frame
    target: tuple[float, float, float] = (0.0, 0.0, 55.0)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    fov_deg: float = 24.0
    width: int = 240
    height: int = 240
    depth_noise: float = 0.15          # mm std along the ray
    grazing_dropout: float = 0.25      # |cos| below which points are dropped with rising probability
    edge_noise: float = 0.8            # mm std of the extra jitter of grazing (edge) points
    n_points: int = 2000               # downsampled cloud size (fewer if fewer are seen)
    marker_noise: float = 0.3          # mm std of key-point positions
    marker_min_cos: float = 0.15       # markers seen at a steeper angle are hidden

    def __post_init__(self) -> None:
        _check_positive(self, "fov_deg", "width", "height", "n_points")
        for name in ("depth_noise", "grazing_dropout", "edge_noise", "marker_noise"):
            if getattr(self, name) < 0:
                raise ValueError(f"CameraConfig.{name} must be >= 0, got {getattr(self, name)}")


@dataclass
class SimConfig:
    """The whole twin: geometry, mechanics, actuation, contact, acoustics, camera and run size."""

    name: str = "default"
    seed: int = 0
    n_samples: int = 1000
    trajectories_per_shard: int = 1
    finger: FingerConfig = field(default_factory=FingerConfig)
    fem: FemConfig = field(default_factory=FemConfig)
    servo: ServoConfig = field(default_factory=ServoConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    acoustics: AcousticsConfig = field(default_factory=AcousticsConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    store_mesh: bool = True            # write the ground-truth deformed surface per sample

    def __post_init__(self) -> None:
        _check_positive(self, "n_samples", "trajectories_per_shard")
        if not self.name or any(c in self.name for c in "/\\ "):
            raise ValueError(f"SimConfig.name must be a non-empty file-name-safe string, got {self.name!r}")
