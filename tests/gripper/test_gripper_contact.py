"""Opt-in finger-finger contact (poe.sim.gripper_contact): fingers bent into each other end apart
(oracle: poe.sim.finger_contact.pair_depths, Open3D's signed distance of the envelope vertices), the
pair term's gradient is its energy's (finite differences) and conserves momentum, and with the switch
off the simulation is bit for bit what it was (a golden digest of the code before the switch)."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest

from poe.config import config_hash, config_to_dict, load_config
from poe.sim.finger_contact import pair_depths
from poe.sim.gripper import GripperSimConfig, GripperTwin
from poe.sim.gripper_contact import FingerContactConfig, FingerPairContact
from poe.sim.servo import mm_to_ticks

TINY = "configs/sim/gripper_tiny.yaml"


def _close_two(enabled: bool):
    """Two fingers of the default palm, both bent inward (servo 0) to 3.4 ... 13.4 mm of tendon."""
    cfg = load_config(GripperSimConfig, TINY, ["gripper.n_fingers=2", f"finger_contact.enabled={str(enabled).lower()}"])
    tw = GripperTwin(cfg)
    tw.reset()
    rngs = [np.random.default_rng(0), np.random.default_rng(1)]
    sc = cfg.sim.servo
    for mm in (3.35, 6.7, 10.05, 13.4):
        out = tw.step_fingers([mm_to_ticks(np.array([mm, 0.0]), sc)] * 2, rngs, None)
    env = tw.twins[0].finger.envelope
    E = np.stack([p.to_palm(env.from_full(o["surface"])) for p, o in zip(tw.poses, out)])
    return pair_depths(E, env.faces), out


def test_fingers_pushed_into_each_other_end_apart():
    D_off, _ = _close_two(False)
    D_on, out = _close_two(True)
    assert D_off.max() > 5.0                       # alone, the tips pass through each other
    assert D_on.max() < 0.3                        # together: a penalty contact's residual overlap
    f = [o["finger_force"] for o in out]
    assert f[0] > 0.2 and f[0] == pytest.approx(f[1], rel=1e-9)     # action = reaction
    assert all(o["result"].converged for o in out)
    assert max(o["finger_penetration"] for o in out) == pytest.approx(D_on.max(), abs=0.1)


def test_pair_term_gradient_and_momentum():
    """Two rest fingers on a 25 mm palm, their tips 1-3 mm overlapping, nodes jittered: the gradient is
    the energy's derivative (central differences) and the palm-frame forces sum to zero (translation
    invariance: what pushes i's points is returned on j's triangles)."""
    cfg = load_config(GripperSimConfig, TINY, ["gripper.n_fingers=2", "gripper.palm_radius=25"])
    tw = GripperTwin(cfg)
    poses = tw.poses
    pair = FingerPairContact(tw.twins, poses, stiffness=5.0)
    rng = np.random.default_rng(0)
    x = np.concatenate([t.nodes for t in tw.twins]) + 0.05 * rng.standard_normal((2 * len(tw.twins[0].nodes), 3))
    E = pair.energy(x)
    g, H = pair.gradient_hessian(x)
    assert E > 0 and pair.penetration(x).max() > 1.0
    for _ in range(3):
        d = rng.standard_normal(x.shape)
        h = 1e-5
        fd = (pair.energy(x + h * d) - pair.energy(x - h * d)) / (2 * h)
        assert fd == pytest.approx(float(g @ d.ravel()), rel=2e-3)
    p = len(tw.twins[0].nodes)
    total = sum(poses[k].vectors_to_palm(g.reshape(-1, 3)[k * p:(k + 1) * p].sum(axis=0)) for k in range(2))
    assert np.abs(total).max() < 1e-9 * np.abs(g).max()
    assert abs(H - H.T).max() < 1e-12 and H.diagonal().min() >= 0


def test_switch_off_is_bit_identical_and_keeps_the_hash():
    """The off path's trajectory digest and config hash as before finger contact existed (golden,
    computed at commit 2f239b6 with the same script)."""
    from poe.sim.gripper_generate import simulate_gripper_trajectory

    cfg = load_config(GripperSimConfig, TINY, ["sim.n_samples=3", "sim.trajectory.samples_per_trajectory=3",
                                               "sim.camera.n_points=100", "grasp.probability=1.0"])
    assert "finger_contact" not in config_to_dict(cfg) and config_hash(cfg) == "61201623c37e"
    r = simulate_gripper_trajectory(json.dumps(config_to_dict(cfg), sort_keys=True), 0)
    h = hashlib.sha256()
    for f in r["fingers"]:
        for s in f:
            for a in (s.audio, s.reference, s.mesh_vertices, s.servo_positions, s.tendon_tension, s.cloud, s.keypoints):
                h.update(np.ascontiguousarray(a).tobytes())
    assert h.hexdigest() == "070f7d70fb677f656b1cb250925a40d68c299481cfefec7700e594eec0eb75e8"
    assert r["finger_contact"] == []


def test_config_validation():
    with pytest.raises(ValueError, match=r"FingerContactConfig.max_groups: expected an int >= 1, got 0"):
        FingerContactConfig(max_groups=0)
    with pytest.raises(TypeError, match=r"FingerContactConfig.enabled: expected a bool, got str"):
        FingerContactConfig(enabled="yes")
    on = load_config(GripperSimConfig, TINY, ["finger_contact.enabled=true"])
    assert config_hash(on) != config_hash(load_config(GripperSimConfig, TINY))
    shipped = load_config(GripperSimConfig, "configs/sim/gripper_contact.yaml")
    plain = load_config(GripperSimConfig, "configs/sim/gripper.yaml")
    assert shipped.finger_contact.enabled and shipped.grasp.report_interpenetration
    assert config_to_dict(shipped)["sim"] == config_to_dict(plain)["sim"]    # the same twin otherwise


def test_dataset_exposes_the_finger_contact_record(tmp_path):
    """``GripperDataset.finger_contact`` (S, N, 2): the stored per-sample forces and depths; two fingers
    push each other equally (action = reaction); None when simulated without finger contact."""
    from poe.data.gripper import GRASP_FILE, GripperDataset
    from poe.sim.gripper_generate import simulate_gripper

    base = ["sim.n_samples=3", "sim.trajectory.samples_per_trajectory=3", "sim.camera.n_points=100",
            "gripper.n_fingers=2", "gripper.palm_radius=12", "grasp.probability=0.0"]
    on = load_config(GripperSimConfig, TINY, [*base, "finger_contact.enabled=true"])
    with GripperDataset(simulate_gripper(on, tmp_path / "on", progress=False)) as g:
        fc = g.finger_contact
        assert fc.shape == (3, 2, 2) and fc.dtype == np.float64
        with np.load(g.path / GRASP_FILE) as z:
            np.testing.assert_array_equal(fc, z["finger_contact"])
        assert (fc >= 0).all() and fc[:, 0, 0].max() > 0          # the fingers 12 mm from the axis touch
        np.testing.assert_allclose(fc[:, 0, 0], fc[:, 1, 0], rtol=1e-9)
    off = load_config(GripperSimConfig, TINY, base)
    with GripperDataset(simulate_gripper(off, tmp_path / "off", progress=False)) as g:
        assert g.finger_contact is None
