"""A gripper dataset: per-finger format-v1 files, the reader, and re-synthesis equal to simulation."""

from __future__ import annotations

import numpy as np
import pytest

from poe.audio.excitation import ExcitationConfig
from poe.config import load_config
from poe.data.gripper import GripperDataset
from poe.sim.crosstalk import CrossTalkConfig
from poe.sim.gripper import GripperSimConfig
from poe.sim.gripper_generate import resynthesize_gripper, simulate_gripper

OVERRIDES = ["sim.n_samples=4", "sim.trajectory.samples_per_trajectory=2", "sim.camera.n_points=150",
             "gripper.n_fingers=2", "grasp.probability=1.0"]


@pytest.fixture(scope="module")
def gripper_dir(tmp_path_factory):
    cfg = load_config(GripperSimConfig, "configs/sim/gripper_tiny.yaml", OVERRIDES)
    return simulate_gripper(cfg, tmp_path_factory.mktemp("g") / "grip", progress=False), cfg


def test_layout_and_reader(gripper_dir):
    path, cfg = gripper_dir
    with GripperDataset(path) as g:
        assert g.n_fingers == 2 and len(g) == 4
        assert g.audio(1).shape == (12, 4000) and g.reference(1).shape == (2, 4000)
        np.testing.assert_array_equal(g.audio(1)[6:], g.finger(1).audio(1))
        assert np.all(np.isfinite(g.objects[:, 0]))    # probability 1: every trajectory holds an object
        np.testing.assert_array_equal(g.finger(0).split["test"], g.finger(1).split["test"])
        np.testing.assert_allclose(g.mesh_palm(1, 0), g.poses[1].to_palm(g.finger(1).mesh_vertices(0)))
        assert g.finger(0).attrs["finger_index"] == 0
        with pytest.raises(ValueError, match=r"finger: expected an index in \[0, 1\], got 2"):
            g.finger(2)
    assert simulate_gripper(cfg, path, progress=False) == path   # reused


def test_resynthesis_equals_simulation_and_crosstalk_matters(gripper_dir, tmp_path):
    path, cfg = gripper_dir
    same = resynthesize_gripper(path, tmp_path / "same")
    off = resynthesize_gripper(path, tmp_path / "off", crosstalk=CrossTalkConfig(enabled=False))
    slots = resynthesize_gripper(path, tmp_path / "slots", excitation=ExcitationConfig(scheme="slots"))
    with GripperDataset(path) as a, GripperDataset(same) as b, GripperDataset(off) as c, GripperDataset(slots) as d:
        for k in range(len(a)):
            np.testing.assert_array_equal(a.audio(k), b.audio(k))
            np.testing.assert_array_equal(a.reference(k), b.reference(k))
        np.testing.assert_array_equal(a.finger(0).background, b.finger(0).background)
        assert not np.array_equal(a.audio(0), c.audio(0))
        ref = d.finger(1).reference(0)[0].astype(float)   # 2 fingers: finger 1 plays in [2000, 4000) only
        assert np.std(ref[1000:1990]) < 0.01 * np.std(ref[2200:3900])   # (the codec's high-pass tail decays)
    with pytest.raises(FileNotFoundError, match="no gripper.json; not a gripper dataset"):
        GripperDataset(tmp_path)
