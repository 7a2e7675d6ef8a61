"""The twin's repeatability protocol and the noise model poe.calibrate fits from it."""

from __future__ import annotations

import numpy as np
import pytest

from poe.config import config_from_dict
from poe.sim.config import SimConfig

pytest.importorskip("gmsh")

SMALL = {"name": "rep", "seed": 5, "camera": {"n_points": 200}}


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from poe.sim.repeatability import simulate_repeatability

    cfg = config_from_dict(SimConfig, SMALL)
    return cfg, simulate_repeatability(cfg, tmp_path_factory.mktemp("rep") / "rep.h5", n_poses=2, n_clips=3)


def test_layout_and_noise_levels_recovered(recording):
    from poe.calibrate.noise import fit_noise, protocol_groups
    from poe.data import PoeDataset

    cfg, path = recording
    with PoeDataset(path) as ds:
        g = protocol_groups(ds)
        assert [len(g[k]) for k in ("holding", "torque_off", "silence")] == [6, 3, 3]
        assert np.all(ds.tendon_tension[g["holding"]].sum(axis=1) > 0)
        levels = fit_noise(ds, g, cfg, n_render=4)
    ac = cfg.acoustics
    assert levels["self_noise"] == pytest.approx(ac.self_noise, rel=0.15)
    assert levels["room_noise"] == pytest.approx(ac.room_noise, rel=0.15)
    assert levels["servo_noise"] == pytest.approx(ac.servo_noise, rel=0.25)


def test_feature_snr_of_a_repeatable_excitation_is_far_higher(tmp_path, recording):
    from poe.calibrate.noise import feature_snr, protocol_groups
    from poe.data import PoeDataset
    from poe.sim.repeatability import simulate_repeatability

    _, noisy_path = recording
    clean = config_from_dict(SimConfig, dict(SMALL, acoustics={"excitation": "chirp", "nuisance_scale": 0.0}))
    clean_path = simulate_repeatability(clean, tmp_path / "clean.h5", n_poses=2, n_clips=3)
    snr = {}
    for name, p in (("noisy", noisy_path), ("clean", clean_path)):
        with PoeDataset(p) as ds:
            snr[name] = feature_snr(ds, protocol_groups(ds)["holding"])
    assert snr["clean"]["within_pose"] < 1e-6 * snr["clean"]["between_pose"]   # identical clips of one pose
    assert 1.0 < snr["noisy"]["snr"] < 100.0


def test_not_a_repeatability_recording(tmp_path):
    from poe.calibrate.noise import protocol_groups

    class Fake:
        path, attrs = "x.h5", {}

    with pytest.raises(ValueError, match=r"x.h5: not a repeatability recording \(no attribute protocol.kind"):
        protocol_groups(Fake())
    with pytest.raises(ValueError, match=r"n_poses and n_clips: expected >= 2 each, got 1, 3"):
        from poe.sim.repeatability import simulate_repeatability

        simulate_repeatability(SimConfig(), tmp_path / "r.h5", n_poses=1, n_clips=3)


def test_simulate_cli_repeatability_error(tmp_path, capsys):
    from poe.cli.simulate import main

    assert main(["--config", "configs/sim/tiny.yaml", "--protocol", "repeatability", "--poses", "1",
                 "--out", str(tmp_path / "r.h5")]) == 2
    assert capsys.readouterr().err.strip() == "poe-simulate: error: n_poses and n_clips: expected >= 2 each, got 1, 10"
