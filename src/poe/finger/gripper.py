"""Geometry of a gripper of POE fingers: N fingers mounted on a shared palm.

The palm frame has its origin at the palm centre, +z out of the palm (the fingers' direction at
zero tilt).  Finger ``i`` sits at azimuth ``angles_deg[i]`` on a circle of ``palm_radius`` mm; its
own frame (the single finger's frame: base plane z = 0, axis +z, :class:`~poe.finger.FingerConfig`)
is turned about +z so that its local +x points at the palm centre (the side the tips lean to),
then tilted by ``tilt_deg`` about its local y axis so that the tip leans inward ("tips inward").

>>> g = GripperConfig()
>>> len(g.mounting_poses()), g.n_fingers
(3, 3)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..validation import check_float, check_int

__all__ = ["GripperConfig", "MountingPose"]


@dataclass(frozen=True)
class MountingPose:
    """Rigid pose of one finger on the palm: ``p_palm = rotation @ p_finger + translation``.

    Attributes
    ----------
    rotation : (3, 3) float
    translation : (3,) float
        mm, palm frame.
    """

    rotation: np.ndarray
    translation: np.ndarray

    def to_palm(self, points: np.ndarray) -> np.ndarray:
        """Finger-frame points (..., 3) in the palm frame (..., 3)."""
        return np.asarray(points, dtype=float) @ self.rotation.T + self.translation

    def to_finger(self, points: np.ndarray) -> np.ndarray:
        """Palm-frame points (..., 3) in the finger's frame (..., 3)."""
        return (np.asarray(points, dtype=float) - self.translation) @ self.rotation

    def vectors_to_palm(self, v: np.ndarray) -> np.ndarray:
        """Finger-frame directions (..., 3) in the palm frame."""
        return np.asarray(v, dtype=float) @ self.rotation.T


@dataclass
class GripperConfig:
    """N POE fingers on a shared palm (lengths mm, angles degrees).

    Attributes
    ----------
    n_fingers : int
        Any N >= 1 (default 3).
    palm_radius : float
        Radius of the circle of finger bases (40 mm).
    angles_deg : tuple of float, optional
        Azimuth of each finger on the palm; ``None``: equally spaced from 0 (120 deg apart for 3).
    tilt_deg : float
        Inward lean of every finger about its tangent axis (10 deg: the tips of default fingers
        come 19 mm closer to the axis than the bases, so a 3-finger grasp closes on objects of
        ~10-20 mm radius with moderate bending).
    servo_ids : tuple of int, optional
        Dynamixel ids of the 2N servos on the one bus (finger i: ``servo_ids[2i], servo_ids[2i+1]``);
        ``None``: ``1 .. 2N``.
    """

    n_fingers: int = 3
    palm_radius: float = 40.0
    angles_deg: tuple[float, ...] | None = None
    tilt_deg: float = 10.0
    servo_ids: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        check_int("GripperConfig.n_fingers", self.n_fingers)
        check_float("GripperConfig.palm_radius", self.palm_radius, minimum=0.0, strict=False)
        check_float("GripperConfig.tilt_deg", self.tilt_deg, minimum=-90.0, maximum=90.0)
        if self.angles_deg is not None:
            self.angles_deg = tuple(float(a) for a in self.angles_deg)
            if len(self.angles_deg) != self.n_fingers:
                raise ValueError(f"GripperConfig.angles_deg: expected {self.n_fingers} angles (one per finger), "
                                 f"got {len(self.angles_deg)}")
        if self.servo_ids is not None:
            self.servo_ids = tuple(int(s) for s in self.servo_ids)
            if len(self.servo_ids) != 2 * self.n_fingers or len(set(self.servo_ids)) != len(self.servo_ids):
                raise ValueError(f"GripperConfig.servo_ids: expected {2 * self.n_fingers} distinct ids "
                                 f"(two per finger), got {self.servo_ids}")

    @property
    def azimuths_deg(self) -> tuple[float, ...]:
        """Azimuth (deg) of every finger on the palm."""
        if self.angles_deg is not None:
            return self.angles_deg
        return tuple(360.0 * i / self.n_fingers for i in range(self.n_fingers))

    @property
    def finger_servo_ids(self) -> list[tuple[int, int]]:
        """The two Dynamixel ids of each finger."""
        ids = self.servo_ids or tuple(range(1, 2 * self.n_fingers + 1))
        return [(ids[2 * i], ids[2 * i + 1]) for i in range(self.n_fingers)]

    def mounting_poses(self) -> list[MountingPose]:
        """One :class:`MountingPose` per finger (finger frame -> palm frame)."""
        poses = []
        tilt = math.radians(self.tilt_deg)
        for az_deg in self.azimuths_deg:
            az = math.radians(az_deg)
            # local +x must point from the base to the palm centre: yaw by az + 180 deg
            yaw = az + math.pi
            c, s = math.cos(yaw), math.sin(yaw)
            Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            ct, st = math.cos(tilt), math.sin(tilt)
            Ry = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])  # +z leans towards local +x
            t = self.palm_radius * np.array([math.cos(az), math.sin(az), 0.0])
            poses.append(MountingPose(Rz @ Ry, t))
        return poses
