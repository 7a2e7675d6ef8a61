"""Gripper geometry and the grasped object's contact, against analytic cases and the arm's probe."""

from __future__ import annotations

import numpy as np
import pytest

from poe.finger import GripperConfig
from poe.sim.contact import ProbeContact
from poe.sim.grasp import GraspObject, ObjectContact


def test_default_poses_three_fingers_at_120_deg_tips_inward():
    g = GripperConfig()
    poses = g.mounting_poses()
    assert len(poses) == 3
    for k, p in enumerate(poses):
        az = np.radians(120 * k)
        np.testing.assert_allclose(p.translation, 40 * np.array([np.cos(az), np.sin(az), 0]), atol=1e-12)
        np.testing.assert_allclose(p.rotation @ p.rotation.T, np.eye(3), atol=1e-12)
        tip = p.to_palm(np.array([0.0, 0.0, 110.0]))
        assert np.hypot(*tip[:2]) == pytest.approx(40 - 110 * np.sin(np.radians(10)), abs=1e-9)
        inward = p.vectors_to_palm(np.array([1.0, 0, 0]))
        np.testing.assert_allclose(inward[:2] / np.linalg.norm(inward[:2]), -p.translation[:2] / 40, atol=1e-12)
        np.testing.assert_allclose(p.to_finger(p.to_palm(np.ones(3))), np.ones(3), atol=1e-12)


def test_any_n_and_servo_ids():
    g = GripperConfig(n_fingers=5, servo_ids=tuple(range(11, 21)))
    assert len(g.mounting_poses()) == 5 and g.finger_servo_ids[2] == (15, 16)
    assert GripperConfig(n_fingers=2).finger_servo_ids == [(1, 2), (3, 4)]
    with pytest.raises(ValueError, match=r"GripperConfig.angles_deg: expected 3 angles \(one per finger\), got 2"):
        GripperConfig(angles_deg=(0.0, 90.0))
    with pytest.raises(ValueError, match=r"GripperConfig.servo_ids: expected 4 distinct ids"):
        GripperConfig(n_fingers=2, servo_ids=(1, 1, 2, 3))


def _rot(seed):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_sphere_object_equals_the_arms_probe():
    import scipy.sparse as sp

    rng = np.random.default_rng(0)
    x = rng.normal(size=(40, 3)) * 5
    W = sp.identity(40, format="csr")
    c, r = np.array([1.0, 0.5, -0.5]), 6.0
    probe = ProbeContact(W, c, c.copy(), r, 5.0)
    obj = ObjectContact(W, GraspObject("sphere", c, _rot(1), np.full(3, r)), 5.0)
    assert obj.energy(x) == pytest.approx(probe.energy(x), rel=1e-12) and probe.energy(x) > 0
    g1, H1 = probe.gradient_hessian(x)
    g2, H2 = obj.gradient_hessian(x)
    np.testing.assert_allclose(g2, g1, atol=1e-10)
    np.testing.assert_allclose(H2.toarray(), H1.toarray(), atol=1e-10)
    np.testing.assert_allclose(obj.force_vector(x), probe.force_vector(x), atol=1e-10)


@pytest.mark.parametrize("shape", ["box", "cylinder"])
def test_signed_distance_analytic(shape):
    R = _rot(2)
    h = np.array([4.0, 4.0, 9.0]) if shape == "cylinder" else np.array([3.0, 5.0, 7.0])
    obj = GraspObject(shape, np.array([1.0, 2.0, 3.0]), R, h)
    local = np.array([[h[0] + 2.0, 0, 0], [0, 0, h[2] + 1.5], [h[0] - 0.5, 0, 0], [0, 0, 0],
                      [h[0] + 3.0, 0, h[2] + 4.0]])
    if shape == "box":
        local = np.vstack([local, [[0, h[1] + 1, 0]]])
    expect = [2.0, 1.5, -0.5, -min(h), 5.0] + ([1.0] if shape == "box" else [])
    phi, n = obj.signed_distance(local @ R.T + obj.centre)
    np.testing.assert_allclose(phi, expect, atol=1e-12)
    np.testing.assert_allclose((n @ R)[0], [1, 0, 0], atol=1e-12)   # outward along the local +x face
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    # the gradient is the finite-difference gradient outside
    p = local[4] @ R.T + obj.centre
    fd = [(obj.signed_distance((p + e)[None])[0][0] - obj.signed_distance((p - e)[None])[0][0]) / 2e-6
          for e in 1e-6 * np.eye(3)]
    np.testing.assert_allclose(fd, n[4], atol=1e-6)
