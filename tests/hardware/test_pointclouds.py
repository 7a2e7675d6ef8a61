"""Finger segmentation and marker extraction on synthetic coloured clouds rendered from the finger model."""

from __future__ import annotations

import colorsys

import numpy as np
import pytest

from poe.finger import default_finger
from poe.hardware.config import HSVRange, PointCloudConfig
from poe.hardware.pointclouds import (
    CloudProcessor,
    cluster_points,
    hsv_mask,
    load_calibration,
    read_cloud,
    rgb_to_hsv,
    save_calibration,
)
from poe.hardware.synthetic import bend, render_cloud, toward_markers, write_ply

# Views for a finger whose markers face +x; toward_markers() turns them to the real markers' side.
OBLIQUE_VIEWS = [(-1.0, 0.0, -0.6), (1.0, 0.3, -0.6), (0.0, -1.0, -0.5), (-1.0, -1.0, -1.0)]


@pytest.fixture(scope="module")
def finger():
    return default_finger()


def random_pose(seed: int) -> np.ndarray:
    """A camera ~400 mm from the finger at a random orientation (the calibration to recover)."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    rot = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rot, rng.uniform(-400, 400, 3)
    return t


def test_rgb_to_hsv_matches_colorsys():
    rgb = np.random.default_rng(0).random((500, 3))
    rgb[:5] = [[0, 0, 0], [1, 1, 1], [1, 0, 0], [0.5, 0.5, 0.5], [0, 0, 1]]
    ours = rgb_to_hsv(rgb)
    ref = np.array([colorsys.rgb_to_hsv(*c) for c in rgb])
    ref[:, 0] *= 360
    np.testing.assert_allclose(ours, ref, atol=1e-9)
    u8 = (rgb * 255).astype(np.uint8)
    ref8 = np.array([colorsys.rgb_to_hsv(*(c / 255.0)) for c in u8])
    np.testing.assert_allclose(rgb_to_hsv(u8)[:, 1:], ref8[:, 1:], atol=1e-9)
    with pytest.raises(ValueError, match=r"colors: expected shape \(n, 3\), got \(4,\)"):
        rgb_to_hsv(np.zeros(4))


def test_hsv_mask_wraps_through_red():
    hsv = np.array([[350, 0.9, 0.9], [10, 0.9, 0.9], [180, 0.9, 0.9], [5, 0.1, 0.9]])
    assert hsv_mask(hsv, HSVRange(h_min=340, h_max=20, s_min=0.5)).tolist() == [True, True, False, False]
    assert hsv_mask(hsv, HSVRange(h_min=170, h_max=190)).tolist() == [False, False, True, False]


def test_calibration_formats_round_trip(tmp_path):
    t = random_pose(1)
    np.save(tmp_path / "c.npy", t)
    np.savetxt(tmp_path / "c.txt", t)
    save_calibration(tmp_path / "c.yaml", t)
    metres = t.copy()
    metres[:3, 3] /= 1000
    (tmp_path / "c.json").write_text(
        __import__("json").dumps({"base_from_camera": metres.tolist(), "translation_unit": "m"}))
    for name in ("c.npy", "c.txt", "c.yaml", "c.json"):
        np.testing.assert_allclose(load_calibration(tmp_path / name), t, atol=1e-9)
    np.save(tmp_path / "bad.npy", np.eye(3))
    with pytest.raises(ValueError, match=r"expected a \(4, 4\) homogeneous transform, got shape \(3, 3\)"):
        load_calibration(tmp_path / "bad.npy")
    skew = np.eye(4)
    skew[0, 1] = 0.5
    np.save(tmp_path / "skew.npy", skew)
    with pytest.raises(ValueError, match="is not a rotation"):
        load_calibration(tmp_path / "skew.npy")
    with pytest.raises(OSError, match="calibration file not found"):
        load_calibration(tmp_path / "missing.yaml")


def test_cluster_points_against_known_blobs():
    rng = np.random.default_rng(0)
    blobs = [rng.normal(c, 0.3, (n, 3)) for c, n in (((0, 0, 0), 30), ((10, 0, 0), 20), ((0, 10, 0), 3))]
    clusters = cluster_points(np.vstack(blobs), eps=1.5, min_points=5)
    assert [len(c) for c in clusters] == [30, 20]
    assert set(clusters[1]) == set(range(30, 50))


@pytest.mark.parametrize("view", OBLIQUE_VIEWS)
@pytest.mark.parametrize("angle", [0.0, 0.6])
def test_markers_recovered_within_1mm_through_calibration(finger, view, angle):
    vertices = bend(finger.vertices, angle, 0.4, finger.config.length)
    truth = vertices[finger.keypoint_ids]
    calib = random_pose(hash((view, angle)) % 1000)
    view = toward_markers(finger, view)
    points, colors = render_cloud(finger, vertices, view_dir=view, base_from_camera=calib, noise=0.05, seed=3)
    proc = CloudProcessor(PointCloudConfig(), finger.keypoint_positions, base_from_camera=calib)
    # the previous sample's key points (a few mm off) guide the assignment when bent
    guess = truth + np.random.default_rng(0).normal(0, 3, truth.shape) if angle else None
    obs = proc.process((points, colors), reference=guess)
    err = np.linalg.norm(obs.keypoints - truth, axis=1)
    assert np.all(err[obs.keypoint_visible] < 1.0), err
    # markers facing the camera must be found, markers facing away must be masked
    trimesh = pytest.importorskip("trimesh")
    normals = trimesh.Trimesh(vertices, finger.faces, process=False).vertex_normals[finger.keypoint_ids]
    facing = normals @ (np.asarray(view) / np.linalg.norm(view))
    assert np.all(obs.keypoint_visible[facing < -0.4])
    assert not np.any(obs.keypoint_visible[facing > 0.4])
    assert np.all(np.isnan(obs.keypoints[~obs.keypoint_visible]))


def test_segmentation_keeps_finger_and_drops_table_and_clutter(finger):
    points, colors = render_cloud(finger, view_dir=toward_markers(finger, (-1, 0, -0.6)), seed=5, clutter=False)
    n_finger = len(points)
    cloudy = render_cloud(finger, view_dir=toward_markers(finger, (-1, 0, -0.6)), seed=5, clutter=True)
    obs = CloudProcessor(PointCloudConfig(), finger.keypoint_positions).process(cloudy)
    assert abs(len(obs.cloud) - n_finger) <= 0.01 * n_finger
    # every kept point lies on the finger's surface (independent check: distance to the mesh)
    trimesh = pytest.importorskip("trimesh")
    mesh = trimesh.Trimesh(finger.vertices, finger.faces, process=False)
    _, dist, _ = trimesh.proximity.closest_point(mesh, obs.cloud[::20])
    assert dist.max() < 0.05


def test_two_cameras_see_all_seven(finger):
    calib = np.eye(4)
    a = render_cloud(finger, view_dir=toward_markers(finger, (-1, 0.2, -0.6)), seed=1)
    b = render_cloud(finger, view_dir=toward_markers(finger, (1, -0.2, -0.6)), seed=2)
    merged = (np.vstack([a[0], b[0]]), np.vstack([a[1], b[1]]))
    obs = CloudProcessor(PointCloudConfig(), finger.keypoint_positions, base_from_camera=calib).process(merged)
    assert obs.keypoint_visible.all()
    assert np.linalg.norm(obs.keypoints - finger.keypoint_positions, axis=1).max() < 1.0


def test_ply_file_and_open3d_cloud_inputs_agree(finger, tmp_path):
    o3d = pytest.importorskip("open3d")
    points, colors = render_cloud(finger, view_dir=toward_markers(finger, (-1, 0, -0.6)), seed=7)
    write_ply(tmp_path / "cloud.ply", points, colors)
    read_points, read_colors = read_cloud(tmp_path / "cloud.ply")
    np.testing.assert_allclose(read_points, points, atol=1e-4)
    np.testing.assert_allclose(read_colors, np.round(colors * 255) / 255, atol=1e-6)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.colors = o3d.utility.Vector3dVector(colors)
    o3d.io.write_point_cloud(str(tmp_path / "cloud.pcd"), pcd)
    proc = CloudProcessor(PointCloudConfig(), finger.keypoint_positions)
    from_file = proc.process(tmp_path / "cloud.pcd")
    from_object = proc.process(pcd)
    np.testing.assert_allclose(from_file.keypoints, from_object.keypoints, atol=1e-4, equal_nan=True)


def test_empty_or_wrong_cloud_is_a_clear_error(finger, tmp_path):
    proc = CloudProcessor(PointCloudConfig(), finger.keypoint_positions, base_from_camera=np.eye(4))
    rng = np.random.default_rng(0)
    grey = (rng.uniform(-50, 50, (1000, 3)), np.full((1000, 3), 0.5))
    with pytest.raises(ValueError, match="found 0 finger points, expected at least 200"):
        proc.process(grey)
    with pytest.raises(ValueError, match=r"colors: expected shape \(1000, 3\)"):
        proc.process((grey[0], grey[1][:10]))
    with pytest.raises(OSError, match="point cloud file not found"):
        proc.process(tmp_path / "none.ply")


def test_voxel_downsample_averages_each_occupied_voxel():
    pytest.importorskip("open3d")
    from poe.hardware.pointclouds import _voxel_downsample

    rng = np.random.default_rng(0)
    centres = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 5.0, 2.0], [4.0, 4.0, 4.0]])
    # tight clusters at whole-voxel offsets from the cloud's minimum: each lies inside one voxel
    clusters = [c + rng.uniform(0, 0.02, (20, 3)) for c in centres]
    clusters[0][0] = 0.0
    got = _voxel_downsample(np.concatenate(clusters), 1.0)
    expected = np.array([c.mean(axis=0) for c in clusters])
    order = lambda a: a[np.lexsort(a.T[::-1])]
    np.testing.assert_allclose(order(got), order(expected), atol=1e-12)
