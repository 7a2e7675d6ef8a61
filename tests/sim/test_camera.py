"""Virtual camera: the cloud lies on the visible side of the surface; hidden markers are masked."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from poe.finger import default_finger
from poe.sim.camera import VirtualCamera, vertex_normals
from poe.sim.config import CameraConfig


@pytest.fixture(scope="module")
def camera_and_finger():
    f = default_finger()
    return VirtualCamera(CameraConfig(n_points=1500), f.faces), f


def test_cloud_is_on_the_visible_surface(camera_and_finger):
    cam, f = camera_and_finger
    V = np.asarray(f.vertices)
    cloud, kp, vis = cam.observe(V, f.keypoint_ids, np.random.default_rng(0))
    assert cloud.dtype == np.float32 and cloud.shape == (1500, 3)
    d, j = cKDTree(V).query(cloud)
    assert np.quantile(d, 0.99) < 2.5                      # on the surface (vertex spacing 2.3 mm)
    n = vertex_normals(V, f.faces)[j]
    facing = np.einsum("ij,ij->i", n, cam.eye[None, :] - cloud) > 0
    assert facing.mean() > 0.97                            # only the side facing the camera
    outer = np.zeros(len(V), bool)
    outer[f.outer_ids] = True
    assert outer[j].mean() > 0.97                          # the cavity is never seen


def test_markers_visibility_follows_the_view(camera_and_finger):
    cam, f = camera_and_finger
    V = np.asarray(f.vertices)
    _, kp, vis = cam.observe(V, f.keypoint_ids, np.random.default_rng(0))
    n = vertex_normals(V, f.faces)[f.keypoint_ids]
    to_cam = cam.eye[None, :] - V[f.keypoint_ids]
    facing = np.einsum("ij,ij->i", n, to_cam / np.linalg.norm(to_cam, axis=1, keepdims=True))
    np.testing.assert_array_equal(vis, facing > cam.config.marker_min_cos)
    assert np.all(np.isnan(kp[~vis]))
    err = np.linalg.norm(kp[vis] - V[f.keypoint_ids][vis], axis=1)
    assert np.all(err < 5 * cam.config.marker_noise * np.sqrt(3))


def test_probe_occludes_and_is_segmented_out(camera_and_finger):
    cam, f = camera_and_finger
    V = np.asarray(f.vertices)
    rng = np.random.default_rng(1)
    free, _, _ = cam.observe(V, f.keypoint_ids, rng)
    # A big sphere between the camera and the finger's middle.
    centre = 0.75 * np.array([0.0, 0.0, 55.0]) + 0.25 * cam.eye
    blocked, _, _ = cam.observe(V, f.keypoint_ids, np.random.default_rng(1), probe=(centre, 25.0))
    assert len(blocked) < len(free) or np.linalg.norm(blocked.mean(0) - free.mean(0)) > 2.0
    assert np.all(np.linalg.norm(blocked - centre, axis=1) > 25.0 - 1.0)   # no probe points
