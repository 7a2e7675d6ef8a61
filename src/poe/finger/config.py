"""Configuration of the POE finger geometry, tendons, microphones and markers."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from ..validation import check_fields, checked

__all__ = ["FingerConfig"]


def _positive(name: str, value) -> None:
    if not value > 0:
        raise ValueError(f"{name} must be > 0, got {value}")


def _default_mic_heights() -> tuple[float, ...]:
    # mic1 is nearest to the base speaker, mic6 farthest (the paper: "microphone 6 is much
    # further away from the speaker").
    return (15.0, 27.0, 39.0, 51.0, 63.0, 75.0)


def _default_mic_angles() -> tuple[float, ...]:
    # Two triads 120 degrees apart, rotated by 60 degrees, none on a tendon plane, so that
    # bends toward +x / -x / +y / -y each excite a different pattern.
    return (30.0, 150.0, 270.0, 90.0, 210.0, 330.0)


def _default_marker_heights() -> tuple[float, ...]:
    # Six markers zig-zag up the outer wall; the seventh sits on the tip cap.
    return (25.0, 40.0, 55.0, 70.0, 85.0, 98.0, 106.0)


def _default_marker_angles() -> tuple[float, ...]:
    # Markers must face the (single, fixed) structured-light camera to be observed at all; the
    # twin's camera looks from azimuth ~235 degrees, so the markers alternate 40 degrees either
    # side of it (a marker on the far side would never be seen and could not supervise POE-M).
    return (195.0, 275.0, 215.0, 255.0, 195.0, 275.0, 235.0)


@dataclass
class FingerConfig:
    """Geometry of the POE finger (all lengths in mm, angles in degrees about +z).

    The finger axis is +z with the base plane at z = 0 and the tip at ``z = length``.
    Angle 0 is +x, angle 90 is +y.

    Attributes
    ----------
    length : float
        Overall length, base plane to tip (paper: 110 mm).
    base_radius, tip_radius : float
        Outer radius at the base and where the tip cap starts (the outer wall tapers linearly).
    tip_shape : {"rounded", "flat"}
        A half-ellipsoid cap of height ``tip_cap_height`` or a flat disk.
    cavity_base_radius, cavity_tip_radius, cavity_depth : float
        The central conical cavity, open at the base (closed by the speaker mount), with a rounded end.
    tendon_count : int
        Number of tendon channels, evenly spaced from angle 0 (four: +x, +y, -x, -y).
    tendon_depth : float
        Channel depth below the outer surface.
    tendon_anchor_height : float
        Height of the tendon anchors in the tip.
    mic_heights, mic_angles : tuple of float
        Microphone positions (index 0 is the paper's mic1), embedded mid-wall.
    marker_heights, marker_angles : tuple of float
        The seven red key-point markers on the outer surface.
    edge_length : float
        Target edge length of the rest surface mesh (2.3 mm gives about 2,500 vertices).
    base_clamp_height : float
        Vertices with z <= this are clamped (the fixed base).
    """

    length: float = checked(110.0, _positive)
    base_radius: float = checked(15.0, _positive)
    tip_radius: float = checked(8.75, _positive)
    tip_shape: Literal["rounded", "flat"] = "rounded"
    tip_cap_height: float = 8.75
    cavity_base_radius: float = checked(8.0, _positive)
    cavity_tip_radius: float = checked(2.0, _positive)
    cavity_depth: float = checked(95.0, _positive)
    tendon_count: int = 4
    tendon_depth: float = checked(1.0, _positive)
    tendon_anchor_height: float = 100.0
    mic_heights: tuple[float, ...] = field(default_factory=_default_mic_heights)
    mic_angles: tuple[float, ...] = field(default_factory=_default_mic_angles)
    marker_heights: tuple[float, ...] = field(default_factory=_default_marker_heights)
    marker_angles: tuple[float, ...] = field(default_factory=_default_marker_angles)
    edge_length: float = checked(2.3, _positive)
    base_clamp_height: float = 0.0

    def __post_init__(self) -> None:
        self.mic_heights = tuple(float(v) for v in self.mic_heights)
        self.mic_angles = tuple(float(v) for v in self.mic_angles)
        self.marker_heights = tuple(float(v) for v in self.marker_heights)
        self.marker_angles = tuple(float(v) for v in self.marker_angles)
        check_fields(self, "FingerConfig")
        if self.tip_shape not in ("rounded", "flat"):
            raise ValueError(f"FingerConfig.tip_shape must be 'rounded' or 'flat', got {self.tip_shape!r}")
        if self.tip_shape == "rounded" and not 0 < self.tip_cap_height < self.length:
            raise ValueError(f"FingerConfig.tip_cap_height must be in (0, length), got {self.tip_cap_height}")
        if self.cavity_depth >= self.body_length:
            raise ValueError(
                f"FingerConfig.cavity_depth ({self.cavity_depth}) must be below the tip cap "
                f"(body length {self.body_length})")
        if self.cavity_tip_radius > self.cavity_base_radius:
            raise ValueError("FingerConfig.cavity_tip_radius must be <= cavity_base_radius")
        if self.cavity_base_radius + 2 * self.tendon_depth >= self.base_radius:
            raise ValueError("FingerConfig: the wall at the base is thinner than the tendon channels need")
        if self.tendon_count not in (2, 4):
            raise ValueError(f"FingerConfig.tendon_count must be 2 or 4, got {self.tendon_count}")
        if not 0 < self.tendon_anchor_height <= self.body_length:
            raise ValueError(
                f"FingerConfig.tendon_anchor_height must be in (0, {self.body_length}], got {self.tendon_anchor_height}")
        if len(self.mic_heights) != len(self.mic_angles) or not self.mic_heights:
            raise ValueError(
                f"FingerConfig: mic_heights and mic_angles must have the same non-zero length, got "
                f"{len(self.mic_heights)} and {len(self.mic_angles)}")
        if len(self.marker_heights) != len(self.marker_angles) or not self.marker_heights:
            raise ValueError(
                f"FingerConfig: marker_heights and marker_angles must have the same non-zero length, got "
                f"{len(self.marker_heights)} and {len(self.marker_angles)}")
        for h in self.mic_heights:
            if not 0 < h < self.cavity_depth:
                raise ValueError(f"FingerConfig.mic_heights: {h} is outside the cavity wall (0, {self.cavity_depth})")
        for h in self.marker_heights:
            if not 0 < h <= self.length:
                raise ValueError(f"FingerConfig.marker_heights: {h} is outside (0, {self.length}]")
        if self.base_clamp_height < 0 or self.base_clamp_height >= self.cavity_depth:
            raise ValueError(f"FingerConfig.base_clamp_height must be in [0, cavity_depth), got {self.base_clamp_height}")

    @property
    def body_length(self) -> float:
        """Height where the tapered outer wall meets the tip cap."""
        cap = self.tip_cap_height if self.tip_shape == "rounded" else 0.0
        return self.length - cap

    @property
    def n_mics(self) -> int:
        return len(self.mic_heights)

    @property
    def n_keypoints(self) -> int:
        return len(self.marker_heights)
