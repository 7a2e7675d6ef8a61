"""Finger-finger interpenetration: Open3D's signed distance against trimesh's (an independent
algorithm) on two overlapping rest envelopes, zero for separated ones."""

from __future__ import annotations

import numpy as np
import pytest

from poe.finger import default_finger
from poe.sim.finger_contact import pair_depths, summarise_depths


def test_pair_depths_against_trimesh():
    trimesh = pytest.importorskip("trimesh")
    env = default_finger().envelope
    a = env.vertices
    b = env.vertices + np.array([22.0, 0.0, 5.0])      # overlapping: 22 mm apart, radius up to 15 mm
    c = env.vertices + np.array([0.0, 100.0, 0.0])     # far away
    D = pair_depths(np.stack([a, b, c]), env.faces)
    want = trimesh.proximity.signed_distance(trimesh.Trimesh(a, env.faces, process=False), b)   # > 0 inside
    assert D[0, 1] == pytest.approx(max(0.0, want.max()), abs=1e-3) and D[0, 1] > 1.0
    back = trimesh.proximity.signed_distance(trimesh.Trimesh(b, env.faces, process=False), a)
    assert D[1, 0] == pytest.approx(back.max(), abs=1e-3)             # the same overlap seen from finger 1
    assert np.all(D[:, 2] == 0) and np.all(D[2] == 0) and np.all(np.diag(D) == 0)
    s = summarise_depths(np.stack([D, np.zeros((3, 3))]))
    assert s["samples"] == 2 and s["fraction_over_0mm"] == 0.5 and s["max_mm"] == D.max()
    with pytest.raises(ValueError, match=r"envelopes: expected shape \(N, ne, 3\), got \(1929, 3\)"):
        pair_depths(a, env.faces)


def test_simulation_reports_interpenetration_opt_in(tmp_path):
    """grasp.report_interpenetration=true adds grasp.npz's interpenetration (the depths of the stored
    meshes) and leaves the config hash of the default (off) unchanged."""
    from poe.config import config_hash, load_config
    from poe.data.gripper import GripperDataset
    from poe.sim.finger_contact import gripper_depths
    from poe.sim.gripper import GripperSimConfig
    from poe.sim.gripper_generate import simulate_gripper

    base = ["sim.n_samples=4", "sim.trajectory.samples_per_trajectory=4", "sim.camera.n_points=100",
            "gripper.n_fingers=2", "grasp.probability=1.0"]
    off = load_config(GripperSimConfig, "configs/sim/gripper_tiny.yaml", base)
    on = load_config(GripperSimConfig, "configs/sim/gripper_tiny.yaml", [*base, "grasp.report_interpenetration=true"])
    assert config_hash(off) == config_hash(load_config(GripperSimConfig, "configs/sim/gripper_tiny.yaml",
                                                       [*base, "grasp.report_interpenetration=false"]))
    assert config_hash(on) != config_hash(off)
    with GripperDataset(simulate_gripper(on, tmp_path / "g", progress=False)) as g:
        assert g.interpenetration.shape == (4, 2, 2)
        np.testing.assert_allclose(g.interpenetration, gripper_depths(g), atol=1e-4)   # float32 meshes stored
