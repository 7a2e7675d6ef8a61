import numpy as np
import pytest

from poe.models.surface_samples import SurfaceSamples


def test_samples_follow_affine_maps_and_area(finger):
    V, F = np.asarray(finger.vertices), np.asarray(finger.faces)
    s = SurfaceSamples(V, F, 20000, seed=3)
    rng = np.random.default_rng(0)
    A, t = rng.normal(size=(3, 3)), rng.normal(size=3)
    # barycentric mapping commutes with affine maps of the vertices (an exact identity)
    np.testing.assert_allclose(s.points(V @ A.T + t), s.points(V) @ A.T + t, atol=1e-9)
    # area weighting: the share of samples on the outer faces matches their share of the area
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    outer = finger.outer_face_mask()
    share = area[outer].sum() / area.sum()
    got = outer[s.face_ids].mean()
    assert abs(got - share) < 4 * np.sqrt(share * (1 - share) / len(s))
    # deterministic and barycentric coordinates valid
    again = SurfaceSamples(V, F, 20000, seed=3)
    np.testing.assert_array_equal(again.points(V), s.points(V))
    assert np.all(s.barycentric >= -1e-12) and np.allclose(s.barycentric.sum(1), 1)


def test_outer_samples_lie_on_the_outer_wall(finger):
    s = SurfaceSamples(finger.vertices, finger.faces, 2000, face_mask=finger.outer_face_mask())
    p = s.points(finger.vertices)
    body = p[:, 2] < finger.config.length - 15
    r = np.hypot(p[body, 0], p[body, 1])
    # chords of a ~2.3 mm mesh lie at most a fraction of a mm inside the analytic outer radius
    assert np.all(np.abs(r - finger.outer_radius(p[body, 2])) < 0.5)


def test_errors(finger):
    with pytest.raises(ValueError, match=r"vertices: expected shape \(v, 3\), got \(4, 2\)"):
        SurfaceSamples(np.zeros((4, 2)), finger.faces, 10)
    s = SurfaceSamples(finger.vertices, finger.faces, 10)
    with pytest.raises(ValueError, match=r"vertices: expected shape \(2544, 3\)"):
        s.points(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="selects no face"):
        SurfaceSamples(finger.vertices, finger.faces, 10, face_mask=np.zeros(len(finger.faces), bool))
