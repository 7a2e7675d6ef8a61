"""Typed configuration of the POE digital twin (all lengths mm, forces N, stresses MPa).

The classes are named ``Twin*`` where :mod:`poe.hardware` has a class for the real device with the
same role (``TwinServoConfig`` vs ``poe.hardware.ServoConfig``); the old names ``ServoConfig``,
``TrajectoryConfig`` and ``CameraConfig`` still import from here, with a ``DeprecationWarning``.
Every default is argued in docs/sim.md.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Literal

from ..audio.audio_format import AudioFormat
from ..config import OMIT_IF_DEFAULT, renamed_attribute
from ..finger import FingerConfig
from ..validation import check_float, check_range

__all__ = ["FemConfig", "TwinServoConfig", "TwinContactConfig", "TwinTrajectoryConfig", "AcousticsConfig",
           "TwinCameraConfig", "SimConfig"]

_DEPRECATED = {"ServoConfig": "TwinServoConfig", "TrajectoryConfig": "TwinTrajectoryConfig",
               "CameraConfig": "TwinCameraConfig", "ContactConfig": "TwinContactConfig"}


def __getattr__(name: str):
    return renamed_attribute(__name__, name, _DEPRECATED, globals().__getitem__,
                             "{module}.{name} is deprecated; use {new} (the twin's class, not the hardware's)")


def _opt_in(default):
    """An opt-in field: left out of the config's dict and hash while it holds ``default`` (poe.config)."""
    return field(default=default, metadata={OMIT_IF_DEFAULT: True})


def _check_optional_tuple(obj, name: str, length: int | None = None, width: int | None = None) -> None:
    """``obj.name`` is None or a tuple of finite floats (of ``length``; rows of ``width`` when nested)."""
    value = getattr(obj, name)
    if value is None:
        return
    label = f"{type(obj).__name__}.{name}"
    rows = value if width is not None else (value,)
    if length is not None and len(value) != length:
        raise ValueError(f"{label}: expected {length} values, got {len(value)}")
    for row in rows:
        if width is not None and len(row) != width:
            raise ValueError(f"{label}: expected rows of {width} values, got {len(row)}")
        if not all(math.isfinite(v) for v in row):
            raise ValueError(f"{label}: expected finite values, got {value}")


def _check_positive(obj, *names: str) -> None:
    for name in names:
        check_float(f"{type(obj).__name__}.{name}", getattr(obj, name), minimum=0.0)


def _check_nonnegative(obj, *names: str) -> None:
    for name in names:
        check_float(f"{type(obj).__name__}.{name}", getattr(obj, name), minimum=0.0, strict=False)


def _check_range(obj, name: str) -> None:
    check_range(f"{type(obj).__name__}.{name}", getattr(obj, name))


def _check_probability(obj, *names: str) -> None:
    for name in names:
        check_float(f"{type(obj).__name__}.{name}", getattr(obj, name), minimum=0.0, strict=False, maximum=1.0)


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
    # Opt-in (docs/calibration.md, the out-of-family stand-in): the elements whose centroid lies within
    # tip_stiff_length of the tip get youngs_modulus * tip_stiffness_factor (a tip plug cast from a
    # harder silicone). 1.0 (default) is the homogeneous finger; left out of the config hash then.
    tip_stiffness_factor: float = _opt_in(1.0)
    tip_stiff_length: float = _opt_in(15.0)   # mm from the tip

    def __post_init__(self) -> None:
        _check_positive(self, "youngs_modulus", "stiffness_correction", "edge_length", "anchor_radius", "tol_force",
                        "tol_length", "max_iter", "tip_stiffness_factor", "tip_stiff_length")
        if not 0 <= self.poisson_ratio < 0.5:
            raise ValueError(f"FemConfig.poisson_ratio must be in [0, 0.5), got {self.poisson_ratio}")


@dataclass
class TwinServoConfig:
    """Two XC330 servos with pulleys and four nylon tendons (the twin's, not ``poe.hardware.ServoConfig``).

    The series stiffness of a tendon is derived, ``EA / L`` (:attr:`tendon_stiffness`).  Each tendon
    has a length offset at the centre pose, sampled once per dataset seed from ``tendon_preload``
    (negative: slack to take up; positive: pretension ``k * offset``).  The routing friction is a
    play operator whose half width grows with the accumulated bend of the tendon's path
    (capstan, :class:`poe.sim.servo.ServoModel`); ``channel_friction = 0`` leaves the constant ``play``.
    """

    ticks_per_rev: int = 4096
    center_tick: int = 2048
    pulley_radius: float = 8.0         # mm
    max_angle_deg: float = 170.0       # largest servo rotation from the centre in trajectories
    play: float = 0.8                  # mm, half width of the dead band at zero bend (bushings, pulley)
    tendon_diameter: float = 0.5       # mm, nylon monofilament
    tendon_modulus: float = 3000.0     # MPa, nylon 6/6 monofilament (2-4 GPa)
    tendon_length: float = 150.0       # mm, free length from the pulley to the tip anchor
    tendon_preload: tuple[float, float] = (-1.0, 0.25)  # mm, per-tendon length offset at the centre pose
    channel_friction: float = 0.3      # capstan coefficient mu of nylon in the silicone channel
    servo_compliance: float = 1.5      # encoder ticks lost per N of tendon tension (P-controller droop)
    encoder_noise: float = 1.0         # ticks (std)
    # Opt-in: each tendon's centre-pose length offset (mm), given instead of drawn from tendon_preload
    # with the dataset seed (a calibrated twin states them). None (default): drawn.
    tendon_offsets: tuple[float, ...] | None = _opt_in(None)

    def __post_init__(self) -> None:
        _check_positive(self, "ticks_per_rev", "pulley_radius", "max_angle_deg", "tendon_diameter",
                        "tendon_modulus", "tendon_length")
        _check_nonnegative(self, "play", "channel_friction", "servo_compliance", "encoder_noise")
        _check_range(self, "tendon_preload")
        if self.tendon_offsets is not None:
            self.tendon_offsets = tuple(float(v) for v in self.tendon_offsets)
        _check_optional_tuple(self, "tendon_offsets")

    @property
    def tendon_stiffness(self) -> float:
        """Series stiffness ``E * pi d^2 / 4 / L`` of one tendon (N/mm)."""
        return self.tendon_modulus * math.pi * self.tendon_diameter**2 / 4.0 / self.tendon_length


@dataclass
class TwinContactConfig:
    """The robot arm's rigid end-effector pushing the finger in contact episodes.

    An episode: approach along a sampled direction (azimuth uniform, elevation in ``elevation_deg``)
    aimed at the finger's centre line at a sampled rest height; first touch; push ``travel`` mm
    further (times ``travel_scale``) in ``steps`` samples; with ``sweep_probability`` sweep sideways
    by ``sweep`` mm in ``sweep_steps`` samples; ``retract_steps`` samples backing out.  The arm's
    compliant controller stops advancing at ``force_limit``.  Contact is frictionless (docs/sim.md).
    """

    episode_probability: float = 0.3   # chance that a hold between waypoints becomes a contact episode
    shape: Literal["sphere", "capsule"] = "sphere"
    radius: float = 6.0                # mm, end-effector tip radius
    capsule_length: float = 30.0       # mm, axis length of a capsule end-effector (shape = capsule)
    height: tuple[float, float] = (25.0, 105.0)      # aim heights on the rest finger (mm)
    elevation_deg: tuple[float, float] = (-45.0, 45.0)  # approach elevation above the horizontal
    travel: tuple[float, float] = (3.0, 25.0)        # push past first touch (mm)
    travel_scale: float = 1.0          # multiplies ``travel`` (and ``sweep``): one knob for a sensitivity grid
    force_limit: float = 5.0           # N, the arm's compliant controller stops here
    steps: int = 3                     # push samples per episode
    sweep_probability: float = 0.5
    sweep: tuple[float, float] = (5.0, 15.0)         # sideways sweep in contact (mm)
    sweep_steps: int = 2
    retract_steps: int = 1             # samples while backing out (at half the reached travel)
    stiffness: float = 5.0             # penalty stiffness per surface vertex, N/mm
    max_substep: float = 3.0           # mm of probe motion per quasi-static solve (half the radius)

    def __post_init__(self) -> None:
        _check_probability(self, "episode_probability", "sweep_probability")
        _check_positive(self, "radius", "capsule_length", "steps", "stiffness", "force_limit", "max_substep")
        _check_nonnegative(self, "travel_scale", "sweep_steps", "retract_steps")
        for name in ("height", "elevation_deg", "travel", "sweep"):
            _check_range(self, name)
        if not (-90 <= self.elevation_deg[0] and self.elevation_deg[1] <= 90):
            raise ValueError(f"TwinContactConfig.elevation_deg must lie in [-90, 90], got {self.elevation_deg}")
        if self.travel[0] < 0 or self.sweep[0] < 0:
            raise ValueError(f"TwinContactConfig.travel and .sweep must be >= 0, got {self.travel}, {self.sweep}")


@dataclass
class TwinTrajectoryConfig:
    """Servo waypoints over the workspace, sampled as a real collection would."""

    samples_per_trajectory: int = 25
    steps_per_move: tuple[int, int] = (2, 5)  # samples while moving between waypoints
    dt: float = 0.5                    # s between samples
    rest_start: bool = True            # every trajectory starts at rest (fresh play state)

    def __post_init__(self) -> None:
        _check_positive(self, "samples_per_trajectory", "dt")
        _check_range(self, "steps_per_move")
        if self.steps_per_move[0] < 1:
            raise ValueError(f"TwinTrajectoryConfig.steps_per_move must be >= 1, got {self.steps_per_move}")


_NUISANCES = ("gain_scatter_db", "response_scatter_db", "self_noise", "room_noise", "servo_noise",
              "temperature_drift")


@dataclass
class AcousticsConfig:
    """Speaker -> cavity duct / wall / structure path -> six microphones, plus nuisances.

    ``sr``, ``clip_s`` and ``background_s`` are the fields of :class:`poe.audio.AudioFormat`
    (:meth:`audio_format`); the old YAML keys ``clip_seconds`` / ``background_seconds`` still load,
    with a ``DeprecationWarning``.  ``nuisance_scale`` multiplies every acoustic nuisance
    (:data:`_NUISANCES`, read them through :meth:`nuisance`).
    """

    sr: int = 16000
    clip_s: float = 0.25
    background_s: float = 1.0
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
    # ASSUMPTION, no source: servo whine amplitude (full scale) per N of total tendon tension. No published
    # acoustic noise of the XC330 nor its coupling into the finger was found (docs/sim.md); not tuned to any method.
    servo_noise: float = 0.002
    servo_fundamental: float = 930.0   # Hz
    nuisance_scale: float = 1.0        # multiplies all six nuisances above (0 = clean)
    level: float = 0.05                # speaker level (full scale = 1.0 after the transfer)
    # The source: a voltage-driven micro speaker, volume acceleration a 2nd-order high-pass at f0 (docs/sim.md).
    # f0: Knowles 2403-260-00001 (11 x 15 x 3.5 mm micro speaker) datasheet, "low resonance frequency (800 Hz)
    # in 1 cm3 closed back cavity" -- a Knowles part comparable to the paper's RAB-series speaker, whose own
    # datasheet we did not find. Q: argued (a damped micro speaker in a sealed back volume, Qts ~ 1), not sourced.
    speaker_f0: float = 800.0          # Hz (0 = ideal volume-velocity source, the model before 0.x)
    speaker_q: float = 1.0
    # The recording chain's own high-pass, first order each. MEMS microphones roll off below tens of Hz (the
    # pressure-equalisation vent; datasheets give -3 dB points of about 20-100 Hz); the array's ADC (AC108-type
    # codec) removes DC with a high-pass of a few to tens of Hz. Typical values, not the exact parts' (docs/sim.md).
    mic_highpass: float = 40.0         # Hz, -3 dB of the MEMS microphones
    adc_highpass: float = 20.0         # Hz, -3 dB of the codec's DC-removal high-pass (also on the loopback)
    adc_passband: float = 0.45         # x sr: the codec's decimation low-pass is flat to here, 0 at sr/2
    adc_latency: int = 64              # samples (4 ms) of codec latency on every channel, loopback included
    ir_length: int = 4096              # samples of impulse response (and of drive warm-up) in the synthesis
    # The loopback reference (samples/reference): the drive as the codec's ADC records it. Assumed, not
    # measured: unit gain re the drive at `level`, a fixed delay of 3 samples (0.19 ms at 16 kHz, the
    # order of a codec's loopback latency), quantised to `dtype` like the microphones (docs/sim.md).
    reference_gain: float = 1.0
    reference_delay: int = 3           # samples
    dtype: Literal["int16", "float32"] = "int16"
    clip_seconds: float | None = None        # deprecated spelling of clip_s
    background_seconds: float | None = None  # deprecated spelling of background_s
    # Opt-in device constants (docs/calibration.md): per-mic gain (dB, one per mic) and response ripple
    # (dB, per mic [c1, s1, c2, s2, c3, s3] of the log-frequency cosines/sines), given instead of drawn from
    # gain_scatter_db / response_scatter_db with the dataset seed (a calibrated twin states them; not
    # scaled by nuisance_scale). None (default): drawn.
    mic_gain_db: tuple[float, ...] | None = _opt_in(None)
    mic_ripple_db: tuple[tuple[float, ...], ...] | None = _opt_in(None)
    # Opt-in physical difference (the out-of-family stand-in): each microphone sits this far (mm, one
    # per mic) above its nominal height along the wall; the file's finger keeps the nominal heights.
    mic_height_offset: tuple[float, ...] | None = _opt_in(None)
    # Opt-in speaker response (a calibrated twin, docs/calibration.md "Acoustic parameters"): a smooth dB curve
    # common to every microphone, [c1, s1, c2, s2, c3, s3] on the ripple basis (AcousticModel.ripple_basis, no
    # constant term: the level is the gains'), applied with the device constants. None (default): none.
    speaker_response_db: tuple[float, ...] | None = _opt_in(None)

    def __post_init__(self) -> None:
        for old, new in (("clip_seconds", "clip_s"), ("background_seconds", "background_s")):
            value = getattr(self, old)
            if value is not None:
                warnings.warn(f"AcousticsConfig.{old} is deprecated; use {new}", DeprecationWarning, stacklevel=3)
                setattr(self, new, float(value))
                setattr(self, old, None)
        _check_positive(self, "sr", "clip_s", "background_s", "structure_speed", "level", "reference_gain")
        _check_nonnegative(self, "reference_delay", "adc_latency", "speaker_f0", "mic_highpass", "adc_highpass")
        _check_positive(self, "speaker_q", "ir_length")
        check_float("AcousticsConfig.adc_passband", self.adc_passband, minimum=0.0, maximum=0.5)
        if self.sr < 16000:
            raise ValueError(f"AcousticsConfig.sr must be >= 16000 Hz, got {self.sr}")
        _check_range(self, "chirp_band")
        _check_nonnegative(self, "duct_loss", "wall_loss", "structure_level", "structure_loss", "contact_damping",
                           "nuisance_scale", *_NUISANCES)
        for name in ("mic_gain_db", "mic_height_offset"):
            if getattr(self, name) is not None:
                setattr(self, name, tuple(float(v) for v in getattr(self, name)))
                _check_optional_tuple(self, name)
        if self.speaker_response_db is not None:
            self.speaker_response_db = tuple(float(v) for v in self.speaker_response_db)
            if len(self.speaker_response_db) != 6:
                raise ValueError(f"AcousticsConfig.speaker_response_db: expected 6 values [c1, s1, c2, s2, c3, s3], "
                                 f"got {len(self.speaker_response_db)}")
        if self.mic_ripple_db is not None:
            self.mic_ripple_db = tuple(tuple(float(v) for v in row) for row in self.mic_ripple_db)
            _check_optional_tuple(self, "mic_ripple_db", width=6)

    def nuisance(self, name: str) -> float:
        """The effective value of nuisance ``name``: its field times :attr:`nuisance_scale`."""
        if name not in _NUISANCES:
            raise ValueError(f"unknown acoustic nuisance {name!r}; expected one of {', '.join(_NUISANCES)}")
        return getattr(self, name) * self.nuisance_scale

    def audio_format(self, n_channels: int = 6) -> AudioFormat:
        """The recording format of the twin's audio (``n_channels`` = the finger's microphones)."""
        return AudioFormat(sr=self.sr, n_channels=int(n_channels), clip_s=self.clip_s, background_s=self.background_s)

    @property
    def n_clip(self) -> int:
        return int(round(self.sr * self.clip_s))

    @property
    def n_background(self) -> int:
        return int(round(self.sr * self.background_s))


@dataclass
class TwinCameraConfig:
    """The twin's structured-light camera (pinhole, ray cast) and HSV segmentation with its errors.

    ``nuisances = False`` switches off the segmentation and marker-detection errors below (the
    depth noise, grazing dropout and edge jitter stay: they are the clean camera).
    """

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
    nuisances: bool = True             # segmentation / marker-detection errors below on or off
    missegmented_share: float = 0.01   # share of cloud points from the base, the arm or silhouette shadows
    marker_miss: float = 0.02          # probability that a visible marker is not detected
    marker_offset: float = 0.03        # probability that a detected marker's centroid is off
    marker_offset_mm: float = 2.0      # size of that offset (mm, random direction)
    marker_swap: float = 0.01          # probability per sample that two neighbouring markers swap labels

    def __post_init__(self) -> None:
        _check_positive(self, "fov_deg", "width", "height", "n_points")
        _check_nonnegative(self, "depth_noise", "grazing_dropout", "edge_noise", "marker_noise", "marker_offset_mm")
        _check_probability(self, "missegmented_share", "marker_miss", "marker_offset", "marker_swap")


@dataclass
class SimConfig:
    """The whole twin: geometry, mechanics, actuation, contact, acoustics, camera and run size."""

    name: str = "default"
    seed: int = 0
    n_samples: int = 1000
    trajectories_per_shard: int = 1
    finger: FingerConfig = field(default_factory=FingerConfig)
    fem: FemConfig = field(default_factory=FemConfig)
    servo: TwinServoConfig = field(default_factory=TwinServoConfig)
    contact: TwinContactConfig = field(default_factory=TwinContactConfig)
    trajectory: TwinTrajectoryConfig = field(default_factory=TwinTrajectoryConfig)
    acoustics: AcousticsConfig = field(default_factory=AcousticsConfig)
    camera: TwinCameraConfig = field(default_factory=TwinCameraConfig)
    store_mesh: bool = True            # write the ground-truth deformed surface per sample
    # opt-in domain randomisation {name: [lo, hi]}, one uniform draw per trajectory (poe.sim.randomize);
    # left out of the dict and hash while empty (every existing dataset and content hash unchanged)
    randomize: dict = field(default_factory=dict, metadata={OMIT_IF_DEFAULT: True})

    def __post_init__(self) -> None:
        _check_positive(self, "n_samples", "trajectories_per_shard")
        if self.randomize:
            from .randomize import check_randomize

            check_randomize(self.randomize, self.finger.tendon_count)
        if not self.name or any(c in self.name for c in "/\\ "):
            raise ValueError(f"SimConfig.name must be a non-empty file-name-safe string, got {self.name!r}")
