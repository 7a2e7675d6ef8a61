"""Typed configs of the hardware parts and of ``poe-collect`` / ``poe-live``.

Every field has an explicit default; values are checked in ``__post_init__``
with ``ValueError``.  Load them from YAML with :func:`poe.config.load_config`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional, Union

__all__ = [
    "ServoConfig",
    "AudioConfig",
    "HSVRange",
    "PointCloudConfig",
    "CameraConfig",
    "TrajectoryConfig",
    "CollectConfig",
    "LiveConfig",
]

_BAUDRATES = (9600, 57600, 115200, 1000000, 2000000, 3000000, 4000000)


def _check_len(name: str, values, n: int) -> None:
    if len(values) != n:
        raise ValueError(f"{name}: expected {n} values (one per servo id), got {len(values)}")


@dataclass
class ServoConfig:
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
        if self.baudrate not in _BAUDRATES:
            raise ValueError(f"servo.baudrate: expected one of {list(_BAUDRATES)}, got {self.baudrate}")
        if not self.ids or len(set(self.ids)) != len(self.ids) or any(not 0 <= i <= 252 for i in self.ids):
            raise ValueError(f"servo.ids: expected distinct ids in 0..252, got {list(self.ids)}")
        n = len(self.ids)
        for name in ("min_positions", "max_positions", "home_positions"):
            _check_len(f"servo.{name}", getattr(self, name), n)
        for i, lo, hi, home in zip(self.ids, self.min_positions, self.max_positions, self.home_positions):
            if not 0 <= lo < hi <= 4095:
                raise ValueError(f"servo {i}: expected 0 <= min_position < max_position <= 4095, got {lo}, {hi}")
            if not lo <= home <= hi:
                raise ValueError(f"servo {i}: home position {home} outside [{lo}, {hi}]")
        if not 0 <= self.profile_velocity <= 32767 or not 0 <= self.profile_acceleration <= 32767:
            raise ValueError("servo.profile_velocity/profile_acceleration: expected 0..32767")
        if self.latency_timer_ms <= 0:
            raise ValueError(f"servo.latency_timer_ms: expected > 0, got {self.latency_timer_ms}")
        if self.position_tolerance < 0 or self.move_timeout_s <= 0 or self.retries < 0:
            raise ValueError("servo: position_tolerance, retries must be >= 0 and move_timeout_s > 0")


@dataclass
class AudioConfig:
    """Speaker excitation and microphone capture through one duplex stream.

    ``channel_map[k]`` is the input channel (0-based, of ``input_channels``)
    that holds microphone ``k``; the ReSpeaker 6-mic array exposes 8 channels.
    ``device`` is a PortAudio device index or a substring of its name (None:
    the default device).
    """

    device: Union[int, str, None] = None
    samplerate: int = 16000
    input_channels: int = 8
    channel_map: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    output_channels: int = 1
    excitation: Literal["white_noise", "chirp", "none"] = "white_noise"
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
        if self.samplerate <= 0:
            raise ValueError(f"audio.samplerate: expected > 0, got {self.samplerate}")
        if self.input_channels < 1 or self.output_channels < 1:
            raise ValueError("audio.input_channels/output_channels: expected >= 1")
        if not self.channel_map or any(not 0 <= c < self.input_channels for c in self.channel_map):
            raise ValueError(
                f"audio.channel_map: expected channels in 0..{self.input_channels - 1}, got {list(self.channel_map)}"
            )
        if len(set(self.channel_map)) != len(self.channel_map):
            raise ValueError(f"audio.channel_map: channels must be distinct, got {list(self.channel_map)}")
        if not 0.0 <= self.amplitude <= 1.0:
            raise ValueError(f"audio.amplitude: expected 0..1, got {self.amplitude}")
        if not 0 < self.chirp_f0 < self.chirp_f1 <= self.samplerate / 2:
            raise ValueError(f"audio.chirp_f0/chirp_f1: expected 0 < f0 < f1 <= samplerate/2, got {self.chirp_f0}, {self.chirp_f1}")
        if self.clip_s <= 0 or self.background_s <= 0 or self.settle_s < 0 or self.chirp_period_s <= 0:
            raise ValueError("audio: clip_s, background_s, chirp_period_s must be > 0 and settle_s >= 0")
        if self.max_overflows < 0:
            raise ValueError("audio.max_overflows: expected >= 0")

    @property
    def n_mics(self) -> int:
        return len(self.channel_map)

    @property
    def clip_samples(self) -> int:
        return int(round(self.clip_s * self.samplerate))

    @property
    def background_samples(self) -> int:
        return int(round(self.background_s * self.samplerate))


@dataclass
class HSVRange:
    """A box in HSV space: hue in degrees [0, 360) (``h_min > h_max`` wraps through 0), s and v in [0, 1]."""

    h_min: float = 0.0
    h_max: float = 360.0
    s_min: float = 0.0
    s_max: float = 1.0
    v_min: float = 0.0
    v_max: float = 1.0

    def __post_init__(self) -> None:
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
    scale_to_mm: float = 1.0
    crop_min: tuple[float, float, float] = (-80.0, -80.0, 1.0)
    crop_max: tuple[float, float, float] = (80.0, 80.0, 140.0)
    finger_hsv: HSVRange = field(default_factory=_finger_hsv)
    marker_hsv: HSVRange = field(default_factory=_marker_hsv)
    include_markers_in_finger: bool = True
    voxel_size: float = 0.0
    marker_cluster_eps: float = 1.5
    marker_min_points: int = 8
    marker_center: Literal["centroid", "enclosing"] = "enclosing"
    marker_radius: float = 2.0
    marker_min_extent: float = 0.9
    marker_max_distance: float = 25.0
    min_finger_points: int = 200

    def __post_init__(self) -> None:
        if self.scale_to_mm <= 0:
            raise ValueError(f"pointcloud.scale_to_mm: expected > 0, got {self.scale_to_mm}")
        if any(lo >= hi for lo, hi in zip(self.crop_min, self.crop_max)):
            raise ValueError(f"pointcloud.crop_min/crop_max: expected min < max, got {self.crop_min}, {self.crop_max}")
        if self.voxel_size < 0 or self.marker_cluster_eps <= 0 or self.marker_min_points < 1:
            raise ValueError("pointcloud: voxel_size >= 0, marker_cluster_eps > 0, marker_min_points >= 1 expected")
        if self.marker_radius <= 0 or not 0 <= self.marker_min_extent <= 1:
            raise ValueError("pointcloud: marker_radius > 0 and 0 <= marker_min_extent <= 1 expected")
        if self.marker_max_distance <= 0 or self.min_finger_points < 1:
            raise ValueError("pointcloud: marker_max_distance > 0 and min_finger_points >= 1 expected")


@dataclass
class CameraConfig:
    """A camera that exports clouds (PLY/PCD) into a directory.

    With ``trigger_command`` set, it is run (shell) to request each capture; the
    newest file that appeared after the request is the sample's cloud.
    """

    directory: Path = Path("captures")
    patterns: tuple[str, ...] = ("*.ply", "*.pcd")
    trigger_command: Optional[str] = None
    timeout_s: float = 10.0
    poll_s: float = 0.02
    settle_s: float = 0.05

    def __post_init__(self) -> None:
        if self.timeout_s <= 0 or self.poll_s <= 0 or self.settle_s < 0:
            raise ValueError("camera: timeout_s and poll_s must be > 0, settle_s >= 0")
        if not self.patterns:
            raise ValueError("camera.patterns: expected at least one glob pattern")


@dataclass
class TrajectoryConfig:
    """Random waypoints over the servo workspace, with dwell and optional pauses.

    ``waypoints`` trajectories are drawn; each goes from the current pose to a
    uniform random goal through ``steps_per_waypoint`` evenly spaced samples.
    Every ``pause_every`` samples (0: never) the collector waits for Enter so
    that the arm can make contact; ``contact`` labels those samples.
    """

    samples: int = 100
    steps_per_waypoint: int = 5
    dwell_s: float = 0.3
    seed: int = 0
    pause_every: int = 0

    def __post_init__(self) -> None:
        if self.samples < 1 or self.steps_per_waypoint < 1:
            raise ValueError("trajectory: samples and steps_per_waypoint must be >= 1")
        if self.dwell_s < 0 or self.pause_every < 0:
            raise ValueError("trajectory: dwell_s and pause_every must be >= 0")


@dataclass
class CollectConfig:
    """``poe-collect``: servos + audio + camera -> one format-v1 file."""

    output: Path = Path("data/hardware.h5")
    servo: ServoConfig = field(default_factory=ServoConfig)
    audio: AudioConfig = field(default_factory=AudioConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    pointcloud: PointCloudConfig = field(default_factory=PointCloudConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    resume: bool = True
    progress: bool = True


@dataclass
class LiveConfig:
    """``poe-live``: audio -> features -> model -> mesh, continuously.

    Windows that are ready together (the loop fell behind, or audio arrived in a
    burst) are all processed up to ``max_backlog`` (newest last); older ones are
    dropped and counted, so latency stays bounded.
    """

    run: Optional[Path] = None
    audio: AudioConfig = field(default_factory=AudioConfig)
    hop_s: float = 1.0 / 30.0
    max_backlog: int = 2
    duration_s: float = 0.0
    display: Literal["auto", "window", "headless"] = "auto"
    output: Optional[Path] = None
    save_every: int = 1
    save_format: Literal["npz", "ply"] = "npz"
    report_every_s: float = 2.0

    def __post_init__(self) -> None:
        if self.hop_s <= 0 or self.duration_s < 0 or self.save_every < 1 or self.report_every_s <= 0:
            raise ValueError("live: hop_s > 0, duration_s >= 0, save_every >= 1, report_every_s > 0 expected")
        if self.max_backlog < 1:
            raise ValueError(f"live.max_backlog: expected >= 1, got {self.max_backlog}")
