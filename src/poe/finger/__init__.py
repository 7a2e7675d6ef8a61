"""The POE finger model: geometry, rest mesh, tendons, microphones and key-point markers.

>>> from poe.finger import default_finger
>>> finger = default_finger()
>>> finger.vertices.shape[1], finger.n_keypoints, finger.n_mics
(3, 7, 6)
"""

from .config import FingerConfig
from .gripper import GripperConfig, MountingPose
from .mesh_checks import check_surface_mesh, edge_face_counts
from .model import Envelope, Finger, default_finger, finger_from_config
from .profile import cavity_radius, outer_radius

__all__ = [
    "Envelope",
    "Finger",
    "FingerConfig",
    "GripperConfig",
    "MountingPose",
    "cavity_radius",
    "check_surface_mesh",
    "default_finger",
    "edge_face_counts",
    "finger_from_config",
    "outer_radius",
]
