"""Typed configs of the hardware parts and of ``poe-collect`` / ``poe-live``.

Every field has an explicit default; values are checked in ``__post_init__`` through
:mod:`poe.validation` (``TypeError`` for a wrong type, ``ValueError`` for a wrong value).  Load them
from YAML with :func:`poe.config.load_config`.

The names say that these describe the robot, not the twin (``poe.sim`` has its own
``ServoConfig``, ``TrajectoryConfig`` and ``CameraConfig`` with other fields): the servo bus is
:class:`ServoBusConfig`, the collection's trajectory :class:`CollectTrajectoryConfig`, the camera
:class:`RGBDCameraConfig`.  The old names still import, with a ``DeprecationWarning``.  Old YAML
spellings still load, with a ``DeprecationWarning``: ``audio.samplerate`` (now ``audio.sr``) and
``audio.excitation: white_noise`` (now ``white``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Literal, Optional, Union

from ..audio.audio_format import AudioFormat
from ..config import renamed_attribute
from ..validation import check_choice, check_fields, check_float, check_int, choice, integer, number

__all__ = [
    "ServoBusConfig",
    "AudioConfig",
    "HSVRange",
    "PointCloudConfig",
    "RGBDCameraConfig",
    "CollectTrajectoryConfig",
    "CollectConfig",
    "LiveConfig",
]

#: deprecated name -> current name (``from poe.hardware.config import ServoConfig`` still works)
DEPRECATED_NAMES = {"ServoConfig": "ServoBusConfig", "TrajectoryConfig": "CollectTrajectoryConfig",
                    "CameraConfig": "RGBDCameraConfig"}

_BAUDRATES = (9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000)


def _check_ints(name: str, values, n: int, *, minimum: int | None = None, maximum: int | None = None) -> None:
    """``values``: ``n`` ints (one per servo id) in ``[minimum, maximum]``."""
    if not isinstance(values, (tuple, list)):
        raise TypeError(f"{name}: expected a list of ints, got {type(values).__name__} {values!r}")
    if len(values) != n:
        raise ValueError(f"{name}: expected {n} values (one per servo id), got {len(values)}")
    for k, value in enumerate(values):
        check_int(f"{name}[{k}]", value, minimum=minimum, maximum=maximum)


def _deprecated(old: str, new: str) -> None:
    warnings.warn(f"{old} is deprecated; use {new}", DeprecationWarning, stacklevel=4)


@dataclass
class ServoBusConfig:
    """Two XC330-M288-T servos on a Protocol 2.0 bus.

    Positions are encoder pulses (4096 per revolution, 2048 = centre).  No goal
    outside ``[min_positions, max_positions]`` is ever sent; the limits are also
    written to the servos' own Min/Max Position Limit registers.  A status packet
    is awaited ``2 * latency_timer_ms + 2`` ms plus its transmission time (the
    SDK's rule, with the USB adapter's latency timer configurable; 16 ms on FTDI).
    """

    port: str = "/dev/ttyUSB0"
    baudrate: int = 57600
    ids: tuple[int, ...] = (1, 2)
    model_number: Optional[int] = 1240
    min_positions: tuple[int, ...] = (1548, 1548)
    max_positions: tuple[int, ...] = (2548, 2548)
    home_positions: tuple[int, ...] = (2048, 2048)
    profile_velocity: int = 100
    profile_acceleration: int = 20
    position_tolerance: int = 8
    move_timeout_s: float = 5.0
    retries: int = 2
    latency_timer_ms: float = 16.0
    write_limits_to_eeprom: bool = True
    reboot_on_error: bool = False

    def __post_init__(self) -> None:
        check_choice("servo.baudrate", self.baudrate, _BAUDRATES)
        if not isinstance(self.ids, (tuple, list)) or not self.ids:
            raise TypeError(f"servo.ids: expected a non-empty list of ints, got {self.ids!r}")
        _check_ints("servo.ids", self.ids, len(self.ids), minimum=0, maximum=252)
        if len(set(self.ids)) != len(self.ids):
            raise ValueError(f"servo.ids: expected distinct ids in 0..252, got {list(self.ids)}")
        if self.model_number is not None:
            check_int("servo.model_number", self.model_number, minimum=0)
        n = len(self.ids)
        for name in ("min_positions", "max_positions", "home_positions"):
            _check_ints(f"servo.{name}", getattr(self, name), n, minimum=0, maximum=4095)
        for i, lo, hi, home in zip(self.ids, self.min_positions, self.max_positions, self.home_positions):
            if not lo < hi:
                raise ValueError(f"servo {i}: expected 0 <= min_position < max_position <= 4095, got {lo}, {hi}")
            if not lo <= home <= hi:
                raise ValueError(f"servo {i}: home position {home} outside [{lo}, {hi}]")
        for name in ("profile_velocity", "profile_acceleration"):
            check_int(f"servo.{name}", getattr(self, name), minimum=0, maximum=32767)
        check_int("servo.position_tolerance", self.position_tolerance, minimum=0)
        check_int("servo.retries", self.retries, minimum=0)
        check_float("servo.move_timeout_s", self.move_timeout_s)
        check_float("servo.latency_timer_ms", self.latency_timer_ms)


@dataclass
class AudioConfig:
    """Speaker excitation and microphone capture through one duplex stream.

    ``channel_map[k]`` is the input channel (0-based, of ``input_channels``)
    that holds microphone ``k``; the ReSpeaker 6-mic array exposes 8 channels.
    ``reference_channels`` are the input channels that carry the speaker drive (the signal sent to
    the speaker, recorded next to the microphones for the ``transfer`` / ``relative`` features): by
    default the ReSpeaker 6-mic array's two playback-loopback channels (6 and 7, 0-based); on another
    interface wire the speaker drive into a spare input and name it here; ``[]`` records none.
    ``device`` is a PortAudio device index or a substring of its name (None:
    the default device).  ``sr`` is the sample rate in Hz; the recording format
    (sr, microphones, clip and background lengths) is :attr:`audio_format`.

    ``samplerate`` is the deprecated YAML spelling of ``sr``: old files still load, with a
    ``DeprecationWarning`` (:data:`RENAMED_KEYS`, see :mod:`poe.config`).
    """

    RENAMED_KEYS: ClassVar[dict[str, str]] = {"samplerate": "sr"}

    device: Union[int, str, None] = None
    sr: int = 16000
    input_channels: int = 8
    channel_map: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    reference_channels: tuple[int, ...] = (6, 7)
    output_channels: int = 1
    excitation: Literal["white", "chirp", "none", "white_noise"] = "white"
    amplitude: float = 0.3
    chirp_f0: float = 20.0
    chirp_f1: float = 8000.0
    chirp_period_s: float = 1.0
    seed: int = 0
    clip_s: float = 0.25
    background_s: float = 1.0
    settle_s: float = 0.05
    blocksize: int = 0
    latency: Union[float, str] = "high"
    dtype: Literal["int16", "float32"] = "int16"
    max_overflows: int = 0

    def __post_init__(self) -> None:
        if self.excitation == "white_noise":
            _deprecated("audio.excitation 'white_noise'", "'white'")
            self.excitation = "white"
        check_choice("audio.excitation", self.excitation, ("white", "chirp", "none"))
        check_int("audio.sr", self.sr)
        check_int("audio.input_channels", self.input_channels)
        check_int("audio.output_channels", self.output_channels)
        if not isinstance(self.channel_map, (tuple, list)):
            raise TypeError(f"audio.channel_map: expected a list of ints, got {self.channel_map!r}")
        if not self.channel_map or any(isinstance(c, bool) or not isinstance(c, int) or not 0 <= c < self.input_channels
                                       for c in self.channel_map):
            raise ValueError(
                f"audio.channel_map: expected channels in 0..{self.input_channels - 1}, got {list(self.channel_map)}"
            )
        if len(set(self.channel_map)) != len(self.channel_map):
            raise ValueError(f"audio.channel_map: channels must be distinct, got {list(self.channel_map)}")
        self._check_reference_channels()
        check_float("audio.amplitude", self.amplitude, strict=False, maximum=1.0)
        if not 0 < self.chirp_f0 < self.chirp_f1 <= self.sr / 2:
            raise ValueError(f"audio.chirp_f0/chirp_f1: expected 0 < f0 < f1 <= sr/2, got {self.chirp_f0}, {self.chirp_f1}")
        for name in ("clip_s", "background_s", "chirp_period_s"):
            check_float(f"audio.{name}", getattr(self, name))
        check_float("audio.settle_s", self.settle_s, strict=False)
        check_int("audio.blocksize", self.blocksize, minimum=0)
        check_int("audio.max_overflows", self.max_overflows, minimum=0)
        check_int("audio.seed", self.seed, minimum=None)

    def _check_reference_channels(self) -> None:
        ref = self.reference_channels
        if not isinstance(ref, (tuple, list)):
            raise TypeError(f"audio.reference_channels: expected a list of ints, got {ref!r}")
        if any(isinstance(c, bool) or not isinstance(c, int) or not 0 <= c < self.input_channels for c in ref) \
                or len(set(ref)) != len(ref):
            raise ValueError(f"audio.reference_channels: expected distinct channels in 0..{self.input_channels - 1}, "
                             f"got {list(ref)}")
        both = sorted(set(ref) & set(self.channel_map))
        if both:
            raise ValueError(f"audio.reference_channels: channels {both} are also in audio.channel_map "
                             f"{list(self.channel_map)}; a channel is a microphone or the speaker drive")
        self.reference_channels = tuple(ref)

    @property
    def n_mics(self) -> int:
        return len(self.channel_map)

    @property
    def n_reference(self) -> int:
        """Reference (speaker-drive loopback) channels recorded next to the microphones (2 by default)."""
        return len(self.reference_channels)

    @property
    def audio_format(self) -> AudioFormat:
        """The recording format: ``sr``, ``n_channels`` (= microphones), ``clip_s``, ``background_s``."""
        return AudioFormat(sr=self.sr, n_channels=self.n_mics, clip_s=float(self.clip_s),
                           background_s=float(self.background_s))

    @property
    def clip_samples(self) -> int:
        """Samples per clip (``audio_format.clip_samples``)."""
        return self.audio_format.clip_samples

    @property
    def background_samples(self) -> int:
        """Samples of the background recording (``audio_format.background_samples``)."""
        return self.audio_format.background_samples


@dataclass
class HSVRange:
    """A box in HSV space: hue in degrees [0, 360) (``h_min > h_max`` wraps through 0), s and v in [0, 1]."""

    h_min: float = number(0.0, strict=False)
    h_max: float = number(360.0, strict=False)
    s_min: float = number(0.0, strict=False)
    s_max: float = number(1.0, strict=False)
    v_min: float = number(0.0, strict=False)
    v_max: float = number(1.0, strict=False)

    def __post_init__(self) -> None:
        check_fields(self, "hsv")
        if not (0 <= self.h_min <= 360 and 0 <= self.h_max <= 360):
            raise ValueError(f"hsv: expected hue bounds in 0..360, got {self.h_min}, {self.h_max}")
        for lo, hi, name in ((self.s_min, self.s_max, "s"), (self.v_min, self.v_max, "v")):
            if not 0 <= lo <= hi <= 1:
                raise ValueError(f"hsv: expected 0 <= {name}_min <= {name}_max <= 1, got {lo}, {hi}")


def _finger_hsv() -> HSVRange:
    # the default finger is pigmented blue-green silicone; tune for yours
    return HSVRange(h_min=150.0, h_max=260.0, s_min=0.25, s_max=1.0, v_min=0.15, v_max=1.0)


def _marker_hsv() -> HSVRange:
    return HSVRange(h_min=340.0, h_max=20.0, s_min=0.5, s_max=1.0, v_min=0.2, v_max=1.0)


@dataclass
class PointCloudConfig:
    """Segmentation of the finger and its red markers in a camera cloud.

    The calibration file holds the 4x4 transform from the camera frame to the
    finger's base frame (mm): ``.npy``, a whitespace text file, or YAML/JSON
    with key ``base_from_camera``.  ``crop_min``/``crop_max`` bound the finger's
    workspace in the base frame (mm) before colour thresholding.  A marker's
    centre is the centre of the smallest ball around its red points
    (``"enclosing"``, exact when at least half the disc is visible) or their mean
    (``"centroid"``, biased toward the visible part at the silhouette).  With
    ``"enclosing"``, a marker whose visible part spans less than
    ``marker_min_extent * marker_radius`` (less than about half the disc is in
    view) is reported as not visible rather than misplaced.
    """

    calibration: Optional[Path] = None
    scale_to_mm: float = number(1.0)
    crop_min: tuple[float, float, float] = (-80.0, -80.0, 1.0)
    crop_max: tuple[float, float, float] = (80.0, 80.0, 140.0)
    finger_hsv: HSVRange = field(default_factory=_finger_hsv)
    marker_hsv: HSVRange = field(default_factory=_marker_hsv)
    include_markers_in_finger: bool = True
    voxel_size: float = number(0.0, strict=False)
    marker_cluster_eps: float = number(1.5)
    marker_min_points: int = integer(8)
    marker_center: Literal["centroid", "enclosing"] = choice("enclosing", ("centroid", "enclosing"))
    marker_radius: float = number(2.0)
    marker_min_extent: float = number(0.9, strict=False, maximum=1.0)
    marker_max_distance: float = number(25.0)
    min_finger_points: int = integer(200)

    def __post_init__(self) -> None:
        check_fields(self, "pointcloud")
        if any(lo >= hi for lo, hi in zip(self.crop_min, self.crop_max)):
            raise ValueError(f"pointcloud.crop_min/crop_max: expected min < max, got {self.crop_min}, {self.crop_max}")


@dataclass
class RGBDCameraConfig:
    """A camera that exports clouds (PLY/PCD) into a directory.

    With ``trigger_command`` set, it is run (shell) to request each capture; the
    newest file that appeared after the request is the sample's cloud.
    """

    directory: Path = Path("captures")
    patterns: tuple[str, ...] = ("*.ply", "*.pcd")
    trigger_command: Optional[str] = None
    timeout_s: float = number(10.0)
    poll_s: float = number(0.02)
    settle_s: float = number(0.05, strict=False)

    def __post_init__(self) -> None:
        check_fields(self, "camera")
        if not self.patterns:
            raise ValueError("camera.patterns: expected at least one glob pattern")


@dataclass
class CollectTrajectoryConfig:
    """Random waypoints over the servo workspace, with dwell and optional pauses.

    ``waypoints`` trajectories are drawn; each goes from the current pose to a
    uniform random goal through ``steps_per_waypoint`` evenly spaced samples.
    Every ``pause_every`` samples (0: never) the collector waits for Enter so
    that the arm can make contact; ``contact`` labels those samples.
    """

    samples: int = integer(100)
    steps_per_waypoint: int = integer(5)
    dwell_s: float = number(0.3, strict=False)
    seed: int = integer(0, minimum=0)
    pause_every: int = integer(0, minimum=0)

    def __post_init__(self) -> None:
        check_fields(self, "trajectory")


@dataclass
class CollectConfig:
    """``poe-collect``: servos + audio + camera -> one format-v1 file.

    ``resume`` continues an existing ``output`` only if it was recorded with the same settings
    (everything that changes the data: see :func:`poe.hardware.collect.resume_differences`);
    ``force_resume`` (``poe-collect --force``) continues it anyway, with a warning naming the
    differing fields.

    ``allow_bad_mics`` (``poe-collect --allow-bad-mics``): collect even when a microphone is dead
    in the start-up background (by default the collector refuses to start, naming it); every
    sample's microphone health is stored in ``samples/mic_status`` either way.
    """

    output: Path = Path("data/hardware.h5")
    servo: ServoBusConfig = field(default_factory=ServoBusConfig)
    audio: AudioConfig = field(default_factory=AudioConfig)
    camera: RGBDCameraConfig = field(default_factory=RGBDCameraConfig)
    pointcloud: PointCloudConfig = field(default_factory=PointCloudConfig)
    trajectory: CollectTrajectoryConfig = field(default_factory=CollectTrajectoryConfig)
    resume: bool = True
    force_resume: bool = False
    allow_bad_mics: bool = False
    progress: bool = True


@dataclass
class LiveConfig:
    """``poe-live``: audio -> features -> model -> mesh, continuously.

    Windows that are ready together (the loop fell behind, or audio arrived in a
    burst) are all processed up to ``max_backlog`` (newest last); older ones are
    dropped and counted, so latency stays bounded. ``contact_run``: a contact-estimator
    run (``poe-train --config configs/contact.yaml``) whose estimate comes with every shape.
    ``exact_hop``, ``prime`` and ``stream_max_iters``: the 100 Hz settings (configs/live_100hz.yaml,
    docs/moving_twin.md "Live at 100 Hz").
    """

    run: Optional[Path] = None
    contact_run: Optional[Path] = None
    audio: AudioConfig = field(default_factory=AudioConfig)
    hop_s: float = 1.0 / 30.0
    max_backlog: int = 2
    duration_s: float = 0.0
    display: Literal["auto", "window", "headless"] = "auto"
    output: Optional[Path] = None
    save_every: int = 1
    save_format: Literal["npz", "ply"] = "npz"
    report_every_s: float = 2.0
    # POE-M only: filter the key points over time before ARAP (poe.models.temporal); "none": as before
    temporal: Literal["none", "kalman"] = "none"
    kalman_accel_std: float = 2000.0   # mm / s^1.5
    kalman_meas_std: float = 3.0       # mm
    # True: a window every round(hop_s * sr) samples exactly (hop_s=0.01: 160 samples, 100 Hz), each
    # window's FFT frames computed afresh; False: the hop rounded to whole FFT hops so that frames are
    # shared between windows (hop_s=0.01: 168 samples, 10.5 ms, 95.2 Hz)
    exact_hop: bool = False
    # POE-M: ARAP iterations per warm-started frame; None: the model's poem.stream_max_iters (3)
    stream_max_iters: Optional[int] = None
    # POE-M: solve one frame of the newest audio before the loop starts (not shown, not counted), so
    # the first window is warm-started instead of a cold solve (~25 iterations) that drops windows
    prime: bool = False

    def __post_init__(self) -> None:
        check_float("live.hop_s", self.hop_s)
        if self.temporal not in ("none", "kalman"):
            raise ValueError(f"live.temporal: expected 'none' or 'kalman', got {self.temporal!r}")
        check_float("live.kalman_accel_std", self.kalman_accel_std, strict=False)
        check_float("live.kalman_meas_std", self.kalman_meas_std)
        check_float("live.duration_s", self.duration_s, strict=False)
        check_float("live.report_every_s", self.report_every_s)
        check_int("live.save_every", self.save_every)
        check_int("live.max_backlog", self.max_backlog)
        if self.stream_max_iters is not None:
            check_int("live.stream_max_iters", self.stream_max_iters)


def __getattr__(name):
    return renamed_attribute(__name__, name, DEPRECATED_NAMES, globals().__getitem__,
                             "{module}.{name} is deprecated (poe.sim has its own {name}); use {new}")
