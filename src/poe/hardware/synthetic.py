"""Synthetic coloured camera clouds of the finger, for dry runs and tests.

:func:`render_cloud` samples the finger's outer surface as a structured-light
camera would see it from one side (back faces culled), paints the seven red
markers as discs around their key points, and adds a grey table and green
clutter.  :func:`bend` gives a constant-curvature pose for a pair of servo
positions, so that a dry run of ``poe-collect`` sees a finger that moves.
"""

from __future__ import annotations

import numpy as np

__all__ = ["bend", "pose_from_servos", "render_cloud", "toward_markers", "write_ply"]

FINGER_RGB = (0.15, 0.55, 0.75)
MARKER_RGB = (0.85, 0.08, 0.08)


def bend(vertices, angle_rad: float, direction_rad: float, length: float) -> np.ndarray:
    """Bend points (n, 3) about the base with constant curvature.

    The finger axis (+z, base at z = 0, ``length`` long) becomes an arc of total
    angle ``angle_rad`` in the plane at azimuth ``direction_rad``.

    Returns
    -------
    (n, 3) float64
    """
    v = np.asarray(vertices, dtype=np.float64)
    if abs(angle_rad) < 1e-9:
        return v.copy()
    c, s = np.cos(direction_rad), np.sin(direction_rad)
    u = v[:, 0] * c + v[:, 1] * s  # coordinate in the bending plane
    w = -v[:, 0] * s + v[:, 1] * c  # normal to it
    z = np.clip(v[:, 2], 0.0, None)
    radius = length / angle_rad
    phi = z / radius
    new_u = radius - (radius - u) * np.cos(phi)
    new_z = (radius - u) * np.sin(phi)
    out = np.stack([new_u * c - w * s, new_u * s + w * c, new_z], axis=1)
    below = v[:, 2] < 0
    out[below] = v[below]
    return out


def pose_from_servos(positions, centre: int = 2048, rad_per_pulse: float = 0.0015) -> tuple[float, float]:
    """(bend angle, bend direction) for servo positions (2,): one servo per bending plane."""
    dx, dy = (np.asarray(positions, dtype=np.float64)[:2] - centre) * rad_per_pulse
    return float(np.hypot(dx, dy)), float(np.arctan2(dy, dx))


def toward_markers(finger, view=(-1.0, 0.0, -0.6)) -> np.ndarray:
    """A camera viewing direction on the markers' side of ``finger``.

    ``view`` is given for a finger whose markers face +x (a camera on the +x side looks along
    -x); it is turned about z by the circular mean azimuth of the finger's markers.

    Returns
    -------
    (3,) float64
    """
    kp = np.asarray(finger.keypoint_positions, dtype=np.float64)
    off_axis = np.hypot(kp[:, 0], kp[:, 1]) > 1e-6
    phi = float(np.arctan2(np.sin(np.arctan2(kp[off_axis, 1], kp[off_axis, 0])).sum(),
                           np.cos(np.arctan2(kp[off_axis, 1], kp[off_axis, 0])).sum()))
    c, s = np.cos(phi), np.sin(phi)
    v = np.asarray(view, dtype=np.float64)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


def render_cloud(finger, vertices=None, *, view_dir=(1.0, 0.0, 0.0), density: float = 4.0,
                 marker_radius: float = 2.0, base_from_camera=None, noise: float = 0.0,
                 color_noise: float = 0.02, clutter: bool = True, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A coloured cloud of the finger as seen along ``view_dir`` (from the camera toward the finger).

    Parameters
    ----------
    finger : poe.finger.Finger
    vertices : (n, 3) float, optional
        Deformed vertices of ``finger``'s rest mesh (default: rest pose).
    view_dir : (3,) float
        Direction the camera looks along, in the base frame.
    density : float
        Surface points per mm^2.
    marker_radius : float
        Radius (mm) of the red marker discs around the key-point vertices.
    base_from_camera : (4, 4) float, optional
        If given, the cloud is returned in the camera frame (inverse of this transform applied).
    noise : float
        Gaussian position noise (mm).

    Returns
    -------
    points : (p, 3) float64
    colors : (p, 3) float64 in [0, 1]
    """
    rng = np.random.default_rng(seed)
    v = finger.vertices if vertices is None else np.asarray(vertices, dtype=np.float64)
    outer = np.zeros(len(v), dtype=bool)
    outer[finger.outer_ids] = True
    faces = finger.faces[outer[finger.faces].all(axis=1)]
    tri = v[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(normal, axis=1)
    view = np.asarray(view_dir, dtype=np.float64)
    view = view / np.linalg.norm(view)
    front = normal @ view < 0
    tri, area = tri[front], area[front]
    counts = rng.poisson(area * density)
    idx = np.repeat(np.arange(len(tri)), counts)
    a, b = rng.random((2, len(idx)))
    flip = a + b > 1
    a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
    t = tri[idx]
    points = t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
    colors = np.tile(FINGER_RGB, (len(points), 1))
    keypoints = v[finger.keypoint_ids]
    near = np.min(np.linalg.norm(points[:, None, :] - keypoints[None], axis=2), axis=1) <= marker_radius
    colors[near] = MARKER_RGB
    if clutter:
        # a grey table under the base and green clutter outside the workspace
        n_table = int(density * 200 * 200 / 8)
        table = np.column_stack([rng.uniform(-100, 100, (n_table, 2)), rng.normal(-2.0, 0.1, n_table)])
        n_box = int(density * 500)
        box = rng.uniform([90, -40, 0], [120, 40, 60], (n_box, 3))
        points = np.vstack([points, table, box])
        colors = np.vstack([colors, np.tile((0.5, 0.5, 0.5), (n_table, 1)), np.tile((0.1, 0.7, 0.1), (n_box, 1))])
    if noise > 0:
        points = points + rng.normal(0, noise, points.shape)
    if color_noise > 0:
        colors = np.clip(colors + rng.normal(0, color_noise, colors.shape), 0, 1)
    if base_from_camera is not None:
        inv = np.linalg.inv(np.asarray(base_from_camera, dtype=np.float64))
        points = points @ inv[:3, :3].T + inv[:3, 3]
    return points, colors


def write_ply(path, points, colors) -> None:
    """Write a binary little-endian PLY with float xyz and uchar rgb (what camera SDKs export)."""
    points = np.asarray(points, dtype="<f4")
    rgb = np.clip(np.round(np.asarray(colors) * 255), 0, 255).astype("u1")
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(points)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    record = np.zeros(len(points), dtype=[("p", "<f4", 3), ("c", "u1", 3)])
    record["p"], record["c"] = points, rgb
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(record.tobytes())
