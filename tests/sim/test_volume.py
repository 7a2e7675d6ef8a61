"""The finger's tet mesh: orientation, volume against the analytic solid of revolution, cache."""

from __future__ import annotations

import numpy as np
import pytest

from poe.finger import FingerConfig, default_finger
from poe.finger.profile import cavity_radius, outer_radius
from poe.finger.volume import mesh_revolved, tet_volumes, volume_mesh


def analytic_volume(cfg: FingerConfig) -> float:
    z = np.linspace(0.0, cfg.length, 20001)
    area = np.pi * (outer_radius(cfg, z) ** 2 - cavity_radius(cfg, z) ** 2)
    return float(np.sum(0.5 * (area[1:] + area[:-1]) * np.diff(z)))


def test_volume_mesh_positive_and_matches_solid_of_revolution(monkeypatch, tmp_path):
    monkeypatch.setenv("POE_CACHE_DIR", str(tmp_path))
    cfg = default_finger().config
    nodes, tets = volume_mesh(cfg, edge_length=6.0)
    assert nodes.dtype == np.float64 and tets.dtype == np.int64
    assert nodes.shape[1] == 3 and tets.shape[1] == 4
    assert 300 < len(nodes) < 1500
    vol = tet_volumes(nodes, tets)
    assert np.all(vol > 0)
    # A faceted mesh of a convex-ish outer wall is slightly smaller than the exact solid.
    assert vol.sum() == pytest.approx(analytic_volume(cfg), rel=0.04)
    # Every node lies in (or on) the silicone.
    r = np.hypot(nodes[:, 0], nodes[:, 1])
    assert np.all(r <= outer_radius(cfg, nodes[:, 2]) + 0.05)
    assert nodes[:, 2].min() == pytest.approx(0.0, abs=1e-9)
    assert nodes[:, 2].max() == pytest.approx(cfg.length, abs=1e-6)


def test_volume_mesh_is_deterministic_and_cached(monkeypatch, tmp_path):
    monkeypatch.setenv("POE_CACHE_DIR", str(tmp_path / "a"))
    n1, t1 = volume_mesh(FingerConfig(), edge_length=5.0)
    assert len(list((tmp_path / "a").glob("*.npz"))) == 1
    monkeypatch.setenv("POE_CACHE_DIR", str(tmp_path / "b"))
    n2, t2 = volume_mesh(FingerConfig(), edge_length=5.0)
    np.testing.assert_array_equal(n1, n2)
    np.testing.assert_array_equal(t1, t2)
    n3, t3 = volume_mesh(FingerConfig(), edge_length=5.0)  # from the cache
    np.testing.assert_array_equal(n1, n3)
    np.testing.assert_array_equal(t1, t3)


def test_finger_volume_mesh_method_uses_it(monkeypatch, tmp_path):
    monkeypatch.setenv("POE_CACHE_DIR", str(tmp_path))
    f = default_finger()
    n, t = f.volume_mesh(edge_length=5.0)
    n2, t2 = volume_mesh(f.config, edge_length=5.0)
    np.testing.assert_array_equal(n, n2)


def test_mesh_revolved_cylinder_volume():
    merid = np.array([[0, 0], [5.0, 0], [5.0, 20.0], [0, 20.0]])
    nodes, tets = mesh_revolved(merid, 2.0)
    assert tet_volumes(nodes, tets).sum() == pytest.approx(np.pi * 25 * 20, rel=0.02)


def test_mesh_revolved_validates_meridian():
    with pytest.raises(ValueError, match=r"meridian: expected shape \(k, 2\)"):
        mesh_revolved(np.zeros((5, 3)), 2.0)
    with pytest.raises(ValueError, match="must lie on the axis"):
        mesh_revolved(np.array([[1.0, 0], [5.0, 0], [5.0, 20.0], [0, 20.0]]), 2.0)


def test_volume_mesh_rejects_bad_edge_length():
    with pytest.raises(ValueError, match="edge_length must be > 0"):
        volume_mesh(FingerConfig(), edge_length=0.0)
