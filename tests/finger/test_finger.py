import numpy as np
import pytest
import trimesh

from poe.finger import FingerConfig, check_surface_mesh, default_finger, finger_from_config
from poe.finger.surface import surface_mesh


def test_default_mesh_is_watertight_and_even(finger):
    V, F = finger.vertices, finger.faces
    assert 2000 <= len(V) <= 3000
    mesh = trimesh.Trimesh(V, F, process=False)  # independent oracle for the mesh checks
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.euler_number == 2  # a closed surface of genus 0 (the cavity is open at the base)
    assert mesh.volume > 0
    lengths = mesh.edges_unique_length
    assert lengths.max() / lengths.min() < 2.5
    assert np.degrees(trimesh.triangles.angles(mesh.triangles).min()) > 25


def test_enclosed_volume_matches_analytic_solid_of_revolution(finger):
    cfg = finger.config
    zb = cfg.body_length
    r1, r2 = cfg.base_radius, cfg.tip_radius
    outer = np.pi / 3 * zb * (r1**2 + r1 * r2 + r2**2) + 2 / 3 * np.pi * r2**2 * cfg.tip_cap_height
    ze = cfg.cavity_depth - cfg.cavity_tip_radius
    c1, c2 = cfg.cavity_base_radius, cfg.cavity_tip_radius
    cavity = np.pi / 3 * ze * (c1**2 + c1 * c2 + c2**2) + 2 / 3 * np.pi * c2**3
    volume = trimesh.Trimesh(finger.vertices, finger.faces, process=False).volume
    assert volume == pytest.approx(outer - cavity, rel=0.01)


def test_base_keypoints_tendons_and_mics(finger):
    cfg = finger.config
    V = finger.vertices
    assert np.all(V[finger.base_ids, 2] == 0.0)
    assert np.all(V[:, 2] >= 0.0)
    assert V[:, 2].max() == pytest.approx(cfg.length)
    assert len(np.setdiff1d(np.flatnonzero(V[:, 2] == 0.0), finger.base_ids)) == 0
    # Key points are mesh vertices on the outer surface, near their configured positions.
    kp = finger.keypoint_positions
    assert kp.shape == (7, 3) and len(np.unique(finger.keypoint_ids)) == 7
    r = np.hypot(kp[:, 0], kp[:, 1])
    np.testing.assert_allclose(r, finger.outer_radius(kp[:, 2]), atol=0.05)
    np.testing.assert_allclose(kp[:, 2], cfg.marker_heights, atol=cfg.edge_length)
    assert set(finger.keypoint_ids) <= set(finger.outer_ids)
    # Tendon channels run inside the silicone, 1 mm below the outer surface.
    pts = finger.tendon_paths.reshape(-1, 3)
    inside = pts[pts[:, 2] > 0]
    assert finger.contains(inside).all()
    depth = finger.outer_radius(inside[:, 2]) - np.hypot(inside[:, 0], inside[:, 1])
    np.testing.assert_allclose(depth, cfg.tendon_depth, atol=1e-9)
    np.testing.assert_allclose(np.degrees(np.arctan2(finger.tendon_paths[:, 5, 1], finger.tendon_paths[:, 5, 0])) % 360,
                               [0, 90, 180, 270], atol=1e-9)
    # Microphones inside the wall, at distinct heights, mic1 nearest the speaker.
    assert finger.contains(finger.mic_positions).all()
    d = np.linalg.norm(finger.mic_positions - finger.speaker_position, axis=1)
    assert np.all(np.diff(d) > 0)


def test_mirror_bends_are_distinguishable_by_mic_layout(finger):
    # No mirror across a tendon plane and no quarter turn maps the microphone layout onto itself,
    # so bends toward +x / -x / +y / -y excite different microphone patterns.
    m = finger.mic_positions
    transforms = [np.diag([-1.0, 1.0, 1.0]), np.diag([1.0, -1.0, 1.0])]
    for k in (1, 2, 3):
        c, s = np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)
        transforms.append(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
    for T in transforms:
        moved = m @ T.T
        nearest = np.linalg.norm(moved[:, None] - m[None], axis=2).min(axis=1)
        assert nearest.max() > 1.0


def test_outer_ids_exclude_cavity(finger):
    V = finger.vertices[finger.outer_ids]
    r = np.hypot(V[:, 0], V[:, 1])
    np.testing.assert_allclose(r, finger.outer_radius(V[:, 2]), atol=1e-3)


def test_deterministic_and_cached():
    a = default_finger()
    b = finger_from_config(FingerConfig())
    assert a is b
    V1, F1 = surface_mesh(FingerConfig())
    np.testing.assert_array_equal(V1, a.vertices)
    np.testing.assert_array_equal(F1, a.faces)
    with pytest.raises(ValueError):
        a.vertices[0, 0] = 1.0  # read-only


@pytest.mark.parametrize("edge, lo, hi", [(4.0, 500, 1200), (1.6, 4000, 7000)])
def test_resolution_is_configurable(edge, lo, hi):
    f = finger_from_config(FingerConfig(edge_length=edge))
    assert lo <= f.n_vertices <= hi
    check_surface_mesh(f.vertices, f.faces)


def test_flat_tip_is_valid():
    f = finger_from_config(FingerConfig(tip_shape="flat", marker_heights=(25, 40, 55, 70, 85, 98, 108)))
    check_surface_mesh(f.vertices, f.faces)
    assert f.vertices[:, 2].max() == pytest.approx(110.0)


def test_metadata_round_trip(finger):
    from poe.finger import Finger

    assert Finger.from_metadata(finger.to_metadata()) is finger


@pytest.mark.parametrize("kwargs, match", [
    ({"length": -1.0}, "length must be > 0"),
    ({"cavity_depth": 105.0}, "cavity_depth"),
    ({"mic_heights": (10.0,)}, "mic_heights and mic_angles"),
    ({"tip_shape": "pointy"}, "tip_shape"),
    ({"marker_heights": (10.0,) * 6 + (200.0,)}, "marker_heights"),
])
def test_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FingerConfig(**kwargs)


def test_check_surface_mesh_errors(finger):
    V, F = np.array(finger.vertices), np.array(finger.faces)
    with pytest.raises(ValueError, match=r"vertices: expected shape \(n, 3\)"):
        check_surface_mesh(V[:, :2], F)
    with pytest.raises(ValueError, match="not watertight"):
        check_surface_mesh(V, F[1:])
    with pytest.raises(ValueError, match="degenerate"):
        G = F.copy()
        G[0, 1] = G[0, 0]
        check_surface_mesh(V, G)
    with pytest.raises(ValueError, match="oriented"):
        G = F.copy()
        G[0] = G[0, ::-1]
        check_surface_mesh(V, G)
    with pytest.raises(ValueError, match="inward"):
        check_surface_mesh(V, F[:, ::-1])
    with pytest.raises(ValueError, match="NaN"):
        W = V.copy()
        W[3] = np.nan
        check_surface_mesh(W, F)


def test_surface_samples_lie_on_the_outer_surface_and_follow_deformation(finger):
    samples = finger.surface_samples(4000, seed=1)
    pts = finger.sample_surface(finger.vertices, samples)
    assert pts.shape == (4000, 3)
    r = np.hypot(pts[:, 0], pts[:, 1])
    # Flat triangles lie at most a sagitta inside the curved outer surface.
    assert np.all(r <= finger.outer_radius(pts[:, 2]) + 1e-6)
    wall = pts[:, 2] < finger.config.body_length
    assert np.all(r[wall] >= finger.outer_radius(pts[wall, 2]) - 0.2)
    # Area weighting: the fraction of samples on the tip cap matches its area fraction (oracle: trimesh).
    mesh = trimesh.Trimesh(finger.vertices, finger.faces, process=False)
    mask = finger.outer_face_mask()
    cap = mesh.triangles_center[:, 2] > finger.config.body_length
    frac = mesh.area_faces[mask & cap].sum() / mesh.area_faces[mask].sum()
    assert np.mean(pts[:, 2] > finger.config.body_length) == pytest.approx(frac, abs=0.03)
    # Same coordinates on a rigidly moved mesh give the moved points.
    R = trimesh.transformations.rotation_matrix(0.3, [1, 0, 0])[:3, :3]
    moved = finger.sample_surface(finger.vertices @ R.T + 5.0, samples)
    np.testing.assert_allclose(moved, pts @ R.T + 5.0, atol=1e-9)
    again = finger.sample_surface(finger.vertices, finger.surface_samples(4000, seed=1))
    np.testing.assert_array_equal(again, pts)
    with pytest.raises(ValueError, match=r"vertices: expected shape \(2544, 3\)"):
        finger.sample_surface(finger.vertices[:10], samples)


def test_envelope_shares_the_outer_wall_and_is_watertight(finger):
    env = finger.envelope
    mesh = trimesh.Trimesh(env.vertices, env.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.euler_number == 2
    cfg = finger.config
    # Oracle: the analytic volume of the solid of revolution without the cavity.
    zb, r1, r2 = cfg.body_length, cfg.base_radius, cfg.tip_radius
    solid = np.pi / 3 * zb * (r1**2 + r1 * r2 + r2**2) + 2 / 3 * np.pi * r2**2 * cfg.tip_cap_height
    assert mesh.volume == pytest.approx(solid, rel=0.01)
    shared = env.full_ids >= 0
    np.testing.assert_array_equal(env.vertices[shared], finger.vertices[env.full_ids[shared]])
    assert set(finger.outer_ids) <= set(env.full_ids[shared])
    np.testing.assert_array_equal(env.vertices[env.keypoint_ids], finger.keypoint_positions)
    assert np.all(env.vertices[env.base_ids, 2] == 0) and np.all(env.vertices[~shared, 2] == 0)
    bent = finger.vertices + np.array([1.0, 2.0, 0.0]) * finger.vertices[:, 2:3] / 100
    out = env.from_full(bent)
    np.testing.assert_allclose(out[shared], bent[env.full_ids[shared]])
    np.testing.assert_array_equal(out[~shared], env.vertices[~shared])
