"""Virtual camera: the cloud lies on the visible side of the surface; hidden markers are masked."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from poe.finger import default_finger
from poe.sim.camera import VirtualCamera, vertex_normals
from poe.sim.config import TwinCameraConfig
from poe.sim.twin import Probe


@pytest.fixture(scope="module")
def camera_and_finger():
    f = default_finger()
    return VirtualCamera(TwinCameraConfig(n_points=1500, nuisances=False), f.faces), f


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
    blocked, _, _ = cam.observe(V, f.keypoint_ids, np.random.default_rng(1), probe=Probe.sphere(centre, 25.0))
    assert len(blocked) < len(free) or np.linalg.norm(blocked.mean(0) - free.mean(0)) > 2.0
    assert np.all(np.linalg.norm(blocked - centre, axis=1) > 25.0 - 1.0)   # no probe points


def _camera(**kw):
    return VirtualCamera(TwinCameraConfig(n_points=1500, **kw), default_finger().faces)


def test_missegmented_share_matches_the_config():
    f = default_finger()
    V = np.asarray(f.vertices)
    clean, _, _ = _camera(nuisances=False).observe(V, f.keypoint_ids, np.random.default_rng(4))
    dirty, _, _ = _camera(missegmented_share=0.1, marker_miss=0.0, marker_offset=0.0, marker_swap=0.0).observe(
        V, f.keypoint_ids, np.random.default_rng(4))
    changed = np.any(clean != dirty, axis=1)
    assert changed.sum() == round(0.1 * len(clean))
    # The replaced points are not on the finger: base plate (>= 3 mm off) or behind the silhouette.
    d, _ = cKDTree(V).query(dirty[changed])
    assert np.median(d) > 2.5
    assert np.quantile(cKDTree(V).query(clean)[0], 0.99) < 2.5


def test_marker_detection_errors():
    f = default_finger()
    V = np.asarray(f.vertices)
    ids = f.keypoint_ids
    _, kp0, vis0 = _camera(nuisances=False, marker_noise=0.0).observe(V, ids, np.random.default_rng(0))
    _, kp, vis = _camera(marker_miss=1.0, missegmented_share=0.0).observe(V, ids, np.random.default_rng(0))
    assert vis0.any() and not vis.any() and np.all(np.isnan(kp))
    _, kp, vis = _camera(marker_noise=0.0, marker_miss=0.0, marker_offset=1.0, marker_offset_mm=2.0,
                         marker_swap=0.0, missegmented_share=0.0).observe(V, ids, np.random.default_rng(0))
    np.testing.assert_array_equal(vis, vis0)
    np.testing.assert_allclose(np.linalg.norm(kp[vis] - V[ids][vis], axis=1), 2.0)
    _, kp, vis = _camera(marker_noise=0.0, marker_miss=0.0, marker_offset=0.0, marker_swap=1.0,
                         missegmented_share=0.0).observe(V, ids, np.random.default_rng(0))
    wrong = np.flatnonzero(np.linalg.norm(kp[vis] - V[ids][vis], axis=1) > 1.0)
    assert len(wrong) == 2 and abs(np.diff(np.flatnonzero(vis)[wrong])[0]) == 1   # two neighbours swapped


def test_all_nuisances_off_is_the_clean_camera():
    """``nuisances=False`` and all-zero shares give the same cloud, markers and random stream."""
    f = default_finger()
    V = np.asarray(f.vertices)
    r1, r2 = np.random.default_rng(9), np.random.default_rng(9)
    a = _camera(nuisances=False).observe(V, f.keypoint_ids, r1)
    b = _camera(missegmented_share=0.0, marker_miss=0.0, marker_offset=0.0, marker_swap=0.0).observe(
        V, f.keypoint_ids, r2)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert r1.random() == r2.random()
